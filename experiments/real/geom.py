"""Small geometry and file helpers shared by the scripts in experiments/real/."""
import json
import math
import os

import numpy as np


def quat_to_R(w, x, y, z):
    """Rotation matrix of the unit quaternion w + xi + yj + zk (Hamilton)."""
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def R_to_quat(R):
    """(qx, qy, qz, qw) of a rotation matrix, qw >= 0."""
    t = np.trace(R)
    if t > 0:
        s = 2.0 * math.sqrt(1.0 + t)
        w, x, y, z = 0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        w, x, y, z = (R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        w, x, y, z = (R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        w, x, y, z = (R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s
    q = np.array([x, y, z, w])
    q /= np.linalg.norm(q)
    return q if q[3] >= 0 else -q


def exp_so3(w):
    """Rotation matrix of the rotation vector w (Rodrigues)."""
    th = float(np.linalg.norm(w))
    K = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    if th < 1e-12:
        return np.eye(3) + K
    return np.eye(3) + math.sin(th) / th * K + (1 - math.cos(th)) / th ** 2 * (K @ K)


def log_so3(R):
    """Rotation vector of a rotation matrix."""
    c = max(-1.0, min(1.0, (np.trace(R) - 1) / 2))
    th = math.acos(c)
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if th < 1e-9:
        return 0.5 * v
    if th > math.pi - 1e-6:  # near pi: from the symmetric part
        A = (R + np.eye(3)) / 2
        i = int(np.argmax(np.diag(A)))
        a = A[:, i] / math.sqrt(A[i, i])
        return th * a
    return th / (2 * math.sin(th)) * v


def rot_angle_deg(R):
    return math.degrees(np.linalg.norm(log_so3(R)))


def wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


# ---- planar parameters of a 6-DoF motion ------------------------------------
# A motion of an optical camera (x right, y down, z forward) from frame a to
# frame b is (t, w): t the position of camera b in camera a's axes, w the
# rotation vector of R = exp(w), the orientation of camera b in camera a's axes.
# Its planar parameters are dice's (forward, left, yaw) for a forward camera,
# taken in the level plane normal to `up`, the world's up direction in camera
# a's axes (up = R_a^T u for camera a's attitude R_a, world from camera, and u
# the world's up: z for TUM and EuRoC, -y for KITTI). With
#   f = the camera's forward axis (0, 0, 1) made level and unit,
#   l = up x f,   h = R[:, 2] (camera b's forward axis),
#   forward = t.f,  left = t.l,  yaw = atan2(h.l, h.f),
# which is the SE(2) motion P_a^-1 P_b of the two poses' planar poses, as dice
# labels them. For a level camera, up = (0, -1, 0): f = (0, 0, 1),
# l = (-1, 0, 0), so forward = t_z, left = -t_x, yaw = atan2(-R02, R22), and
# for small rotations yaw = -w_y.
LEVEL_UP = np.array([0.0, -1.0, 0.0])


def level_axes(up):
    u = np.asarray(up, float) / np.linalg.norm(up)
    f = np.array([0.0, 0.0, 1.0]) - u[2] * u
    f /= np.linalg.norm(f)
    return f, np.cross(u, f)


def planar(t, w, up=LEVEL_UP):
    f, l = level_axes(up)
    h = exp_so3(w)[:, 2]
    return np.array([t @ f, t @ l, math.atan2(h @ l, h @ f)])


def planar_jacobian(w, up=LEVEL_UP, h=1e-6):
    """3x6 Jacobian of planar() with respect to (t, w) at rotation vector w.

    Rows forward and left are exact: (f^T | 0) and (l^T | 0). The yaw row is
    (0 | d yaw/dw) with, for a = h.l, b = h.f,
      d yaw/dw_k = (b * dh/dw_k . l - a * dh/dw_k . f) / (a^2 + b^2),
    dh/dw_k = d exp(w)[:, 2] / dw_k by central differences (step h).
    Level camera: rows (0 0 1 | 0 0 0), (-1 0 0 | 0 0 0), (0 0 0 | 0 -1 0) at w = 0.
    """
    f, l = level_axes(up)
    J = np.zeros((3, 6))
    J[0, :3] = f
    J[1, :3] = l
    hv = exp_so3(w)[:, 2]
    a, b = hv @ l, hv @ f
    for k in range(3):
        d = np.zeros(3)
        d[k] = h
        dh = (exp_so3(w + d)[:, 2] - exp_so3(w - d)[:, 2]) / (2 * h)
        J[2, 3 + k] = (b * (dh @ l) - a * (dh @ f)) / (a * a + b * b)
    return J


def planar_cov(w, cov6, up=LEVEL_UP):
    J = planar_jacobian(w, up)
    return J @ cov6 @ J.T


def planar_delta(t_a, w_a, t_b, w_b, up=LEVEL_UP):
    """planar(a) - planar(b), yaw wrapped."""
    d = planar(t_a, w_a, up) - planar(t_b, w_b, up)
    d[2] = wrap(d[2])
    return d


# ---- files ----------------------------------------------------------------

def read_calib(seq):
    with open(os.path.join(seq, "calib.json")) as f:
        return json.load(f)


def read_tum(path):
    """[(stamp string, 4x4 world-from-camera)] of a TUM trajectory file."""
    out = []
    for line in open(path):
        s = line.split()
        if not s or s[0].startswith("#"):
            continue
        tx, ty, tz, qx, qy, qz, qw = map(float, s[1:8])
        T = np.eye(4)
        T[:3, :3] = quat_to_R(qw, qx, qy, qz)
        T[:3, 3] = (tx, ty, tz)
        out.append((s[0], T))
    return out


def tum_line(stamp, T):
    q = R_to_quat(T[:3, :3])
    t = T[:3, 3]
    return "%s %.9f %.9f %.9f %.9f %.9f %.9f %.9f\n" % (stamp, t[0], t[1], t[2], q[0], q[1], q[2], q[3])


def read_kitti_poses(path):
    out = []
    for line in open(path):
        v = [float(x) for x in line.split()]
        if not v:
            continue
        T = np.eye(4)
        T[:3, :4] = np.array(v).reshape(3, 4)
        out.append(T)
    return out


def kitti_line(T):
    return " ".join("%.9e" % x for x in T[:3, :4].reshape(-1)) + "\n"


def read_rgb(seq):
    """[(stamp string, path)] of rgb.txt, sorted by time."""
    out = []
    for line in open(os.path.join(seq, "rgb.txt")):
        s = line.split()
        if not s or s[0].startswith("#"):
            continue
        out.append((s[0], s[1]))
    out.sort(key=lambda r: float(r[0]))
    return out


def ns_to_seconds(ns):
    """'1403636584763555584' -> '1403636584.763555584' (exact)."""
    ns = int(ns)
    return "%d.%09d" % (ns // 10 ** 9, ns % 10 ** 9)
