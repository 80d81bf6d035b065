#!/usr/bin/env python3
"""A plain visual odometry for the sequences prepare.py writes: the user's own
odometry, whose errors dice learns to predict (not part of dice).

  vo.py SEQ [--camera-axes]       (SEQ has calib.json from prepare.py)

EuRoC (calib kind euroc-stereo), stereo frame to frame:
  at each frame, Shi-Tomasi corners in cam0, matched into cam1 by pyramidal
  KLT (left-right-left check), undistorted, checked against the calibrated
  epipolar geometry and triangulated with the cam0-cam1 transform (baseline
  from the two sensor.yaml); the corners are tracked by KLT into the next cam0
  image (forward-backward check); the motion comes from PnP RANSAC on the
  3D-2D matches, then Gauss-Newton on the inliers' reprojection errors (pixels,
  undistorted), with one re-selection of inliers at 2 px.
KITTI (calib kind kitti-mono), monocular frame to frame:
  Shi-Tomasi corners tracked by KLT into the next image, essential matrix by
  MAGSAC (cv2.USAC_MAGSAC, 1 px; OpenCV's plain RANSAC at 1 px kept a wrong
  hypothesis at frame 86 of KITTI 00, 13 degrees off) and recoverPose, then
  Gauss-Newton on the inliers' Sampson errors over the rotation and the
  translation's direction. A monocular odometry has no
  scale: each step's translation is scaled to the length of the truth's step
  (poses.txt), so the KITTI estimate's step lengths are the truth's and its
  errors are those of rotation and direction only.

The motion of frame k-1 -> k is (t, w): t the position of camera k in camera
k-1's axes, w the rotation vector of camera k's orientation there. The estimate
chains these from the truth's first pose, so both trajectories share the world
frame, and is written as OUT/estimate.txt in the sequence's own format (TUM for
EuRoC, KITTI's 12 numbers for KITTI).

Per motion, also written (frame = the later frame, as rgb.txt or image_0/ names it):
  cramer-rao.csv   frame,cov_0_0,cov_0_1,cov_0_2,cov_1_1,cov_1_2,cov_2_2
      the bound B = s^2 (J^T J)^-1 of the last Gauss-Newton step on the inliers
      (J the residuals' Jacobian in (t, w), s^2 = sum r^2 / (m - n), m
      residuals, n parameters), mapped to dice's planar parameters by
      J_p B J_p^T, J_p = geom.planar_jacobian(w, up) (3x6), in the level plane
      normal to the world's up seen from the earlier camera by the estimate's
      own attitude (up = R_est,k-1^T u, u = z for EuRoC, -y for KITTI), as dice
      labels the motion. With --camera-axes, up = -y of the camera: forward =
      t_z, left = -t_x, yaw = atan2(-R02, R22), J_p rows (0 0 1|0 0 0),
      (-1 0 0|0 0 0), (0 0 0|d yaw/dw), d yaw/dw = (0,-1,0) at w = 0.
      KITTI: B is 5x5 in (w, direction), mapped to (t, w) with t = s d and
      dt/d(direction) = s [e1 e2], so it has no variance along the step.
  robust-shift.csv frame,d0,d1,d2
      delta = z_ls - z_robust in the planar parameters (yaw wrapped): z_ls
      the same Gauss-Newton on all the frame's matches (plain least squares,
      started from the robust motion), z_robust the inlier one, which is the
      motion in estimate.txt.
A frame where the odometry fails (too few tracks or inliers, or a refinement
that does not converge to a finite motion) takes the previous motion (constant
velocity; KITTI: its direction at the truth's step length) and the previous
bound with a zero shift; such frames are counted and printed, and listed in
OUT/vo-failures.txt.
"""
import math
import os
import sys
import time

import cv2
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from geom import (LEVEL_UP, exp_so3, kitti_line, log_so3, planar_cov, planar_delta,  # noqa: E402
                  read_calib, read_kitti_poses, read_rgb, read_tum, tum_line)

cv2.setNumThreads(2)
KLT = dict(winSize=(21, 21), maxLevel=4,
           criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01))


def klt(img_a, img_b, pts, fb=1.0):
    """Tracks pts from img_a into img_b; (pts_b, ok) with a forward-backward check."""
    p = pts.reshape(-1, 1, 2).astype(np.float32)
    q, st, _ = cv2.calcOpticalFlowPyrLK(img_a, img_b, p, None, **KLT)
    r, st2, _ = cv2.calcOpticalFlowPyrLK(img_b, img_a, q, None, **KLT)
    ok = (st.ravel() == 1) & (st2.ravel() == 1) & (np.linalg.norm((r - p).reshape(-1, 2), axis=1) < fb)
    return q.reshape(-1, 2).astype(np.float64), ok


def corners(img, n, dist):
    c = cv2.goodFeaturesToTrack(img, maxCorners=n, qualityLevel=0.01, minDistance=dist, blockSize=7)
    return np.zeros((0, 2)) if c is None else c.reshape(-1, 2).astype(np.float64)


def motion_matrix(t, w):
    T = np.eye(4)
    T[:3, :3] = exp_so3(w)
    T[:3, 3] = t
    return T


def num_jac(f, p, h=1e-6):
    r0 = f(p)
    J = np.empty((r0.size, p.size))
    for k in range(p.size):
        d = np.zeros(p.size)
        d[k] = h
        J[:, k] = (f(p + d) - f(p - d)) / (2 * h)
    return r0, J


def gauss_newton(f, p, iters=15, update=None):
    """Gauss-Newton on residuals f(p); returns (p, r, J) at the last iterate, or None."""
    for _ in range(iters):
        r, J = num_jac(f, p)
        try:
            dp = np.linalg.solve(J.T @ J, -J.T @ r)
        except np.linalg.LinAlgError:
            return None
        p = update(p, dp) if update else p + dp
        if not np.all(np.isfinite(p)):
            return None
        if np.linalg.norm(dp) < 1e-10:
            break
    r, J = num_jac(f, p)
    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(J))):
        return None
    return p, r, J


def bound(r, J):
    m, n = J.shape
    s2 = float(r @ r) / max(m - n, 1)
    return s2 * np.linalg.inv(J.T @ J), s2


def tri(items):
    return [items[0, 0], items[0, 1], items[0, 2], items[1, 1], items[1, 2], items[2, 2]]


class Outputs:
    def __init__(self):
        self.cr, self.shift, self.fail, self.stats = [], [], [], []
        self.prev = None  # (t, w, cov3)

    def add(self, frame, t, w, cov3, delta):
        self.cr.append((frame, tri(cov3)))
        self.shift.append((frame, delta))
        self.prev = (t, w, cov3)

    def write(self, seq):
        with open(os.path.join(seq, "cramer-rao.csv"), "w") as f:
            f.write("frame,cov_0_0,cov_0_1,cov_0_2,cov_1_1,cov_1_2,cov_2_2\n")
            for fr, c in self.cr:
                f.write(fr + "," + ",".join("%.9e" % v for v in c) + "\n")
        with open(os.path.join(seq, "robust-shift.csv"), "w") as f:
            f.write("frame,d0,d1,d2\n")
            for fr, d in self.shift:
                f.write(fr + "," + ",".join("%.9e" % v for v in d) + "\n")
        with open(os.path.join(seq, "vo-failures.txt"), "w") as f:
            f.write("# frame reason (the motion ending at it took the previous one)\n")
            f.writelines("%s %s\n" % x for x in self.fail)


# ---------------------------------------------------------------- stereo ----

def run_stereo(seq, calib, camera_axes):
    c0, c1 = calib["cameras"]["cam0"], calib["cameras"]["cam1"]
    K0, D0 = np.array(c0["K"]), np.array(c0["D"])
    K1, D1 = np.array(c1["K"]), np.array(c1["D"])
    T10 = np.array(calib["T_cam1_cam0"])
    R10, t10 = T10[:3, :3], T10[:3, 3]
    tx = np.array([[0, -t10[2], t10[1]], [t10[2], 0, -t10[0]], [-t10[1], t10[0], 0]])
    E10 = tx @ R10  # n1^T E10 n0 = 0
    P0 = np.hstack([np.eye(3), np.zeros((3, 1))])
    P1 = T10[:3, :4]
    f0 = K0[0, 0]
    frames = read_rgb(seq)
    gt = dict(read_tum(os.path.join(seq, "groundtruth.txt")))
    T = gt[frames[0][0]].copy()
    traj = [T.copy()]
    out = Outputs()

    def load(path):
        return cv2.imread(os.path.join(seq, path), cv2.IMREAD_GRAYSCALE)

    def stereo(left, right):
        p0 = corners(left, 800, 10)
        if len(p0) < 8:
            return p0[:0], np.zeros((0, 3))
        p1, ok = klt(left, right, p0)
        n0 = cv2.undistortPoints(p0.reshape(-1, 1, 2), K0, D0).reshape(-1, 2)
        n1 = cv2.undistortPoints(p1.reshape(-1, 1, 2), K1, D1).reshape(-1, 2)
        h0 = np.hstack([n0, np.ones((len(n0), 1))])
        h1 = np.hstack([n1, np.ones((len(n1), 1))])
        l1 = h0 @ E10.T  # epipolar lines in cam1
        epi = np.abs(np.sum(h1 * l1, axis=1)) / np.linalg.norm(l1[:, :2], axis=1) * f0
        X = cv2.triangulatePoints(P0, P1, n0.T, n1.T)
        X = (X[:3] / X[3]).T
        Z1 = (X @ R10.T + t10)[:, 2]
        ok &= (epi < 1.5) & (X[:, 2] > 0.2) & (X[:, 2] < 40) & (Z1 > 0.2)
        return p0[ok], X[ok]

    def reproj(p, X, u):
        R = exp_so3(p[3:])
        Y = (X - p[:3]) @ R  # rows R^T (X - t)
        z = Y[:, 2]
        return np.column_stack([K0[0, 0] * Y[:, 0] / z + K0[0, 2] - u[:, 0],
                                K0[1, 1] * Y[:, 1] / z + K0[1, 2] - u[:, 1]]).ravel()

    left_prev = load(frames[0][1])
    pts_prev, X_prev = stereo(left_prev, load(frames[0][1].replace("cam0/", "cam1/", 1)))
    n_in = []
    ls_fail = 0
    for k in range(1, len(frames)):
        stamp, path = frames[k]
        up = LEVEL_UP if camera_axes else T[:3, :3].T @ np.array([0.0, 0.0, 1.0])
        left = load(path)
        right = load(path.replace("cam0/", "cam1/", 1))
        res = None
        reason = ""
        if len(pts_prev) >= 12:
            q, ok = klt(left_prev, left, pts_prev)
            X, q = X_prev[ok], q[ok]
            if len(q) >= 12:
                u = cv2.undistortPoints(q.reshape(-1, 1, 2), K0, D0, P=K0).reshape(-1, 2)
                okp, rvec, tvec, inl = cv2.solvePnPRansac(
                    X, u, K0, None, iterationsCount=200, reprojectionError=2.0, confidence=0.999)
                if okp and inl is not None and len(inl) >= 10:
                    R = cv2.Rodrigues(rvec)[0]
                    p = np.concatenate([-R.T @ tvec.ravel(), log_so3(R.T)])
                    inl = inl.ravel()
                    for _ in range(2):  # refine, re-select inliers at 2 px, refine
                        g = gauss_newton(lambda p_: reproj(p_, X[inl], u[inl]), p)
                        if g is None:
                            break
                        p = g[0]
                        e = np.linalg.norm(reproj(p, X, u).reshape(-1, 2), axis=1)
                        new = np.flatnonzero(e < 2.0)
                        if len(new) < 10:
                            g = None
                            break
                        inl = new
                    if g is not None:
                        g = gauss_newton(lambda p_: reproj(p_, X[inl], u[inl]), p, iters=3)
                    if g is not None:
                        p, r, J = g
                        B6, _ = bound(r, J)
                        # plain least squares on all matches in front of the camera
                        front = ((X - p[:3]) @ exp_so3(p[3:]))[:, 2] > 0.05
                        gl = gauss_newton(lambda p_: reproj(p_, X[front], u[front]), p, iters=20)
                        if gl is None or np.linalg.norm(gl[0][:3] - p[:3]) > 1.0:
                            ls_fail += 1
                            delta = np.zeros(3)
                        else:
                            delta = planar_delta(gl[0][:3], gl[0][3:], p[:3], p[3:], up)
                        res = (p[:3], p[3:], planar_cov(p[3:], B6, up), delta)
                        n_in.append(len(inl))
                    else:
                        reason = "refinement failed"
                else:
                    reason = "PnP RANSAC: %s inliers" % (0 if inl is None else len(inl))
            else:
                reason = "%d tracks" % len(q)
        else:
            reason = "%d stereo points" % len(pts_prev)
        if res is None:
            if out.prev is None:
                res = (np.zeros(3), np.zeros(3), np.eye(3) * 1e-4, np.zeros(3))
            else:
                res = (out.prev[0], out.prev[1], out.prev[2], np.zeros(3))
            out.fail.append((path, reason))
        out.add(path, *res)
        T = T @ motion_matrix(res[0], res[1])
        traj.append(T.copy())
        left_prev = left
        pts_prev, X_prev = stereo(left, right)
    with open(os.path.join(seq, "estimate.txt"), "w") as f:
        f.write("# vo.py stereo estimate, chained from the truth's first pose\n"
                "# timestamp tx ty tz qx qy qz qw (world from camera)\n")
        for (stamp, _), Tk in zip(frames, traj):
            f.write(tum_line(stamp, Tk))
    out.write(seq)
    truth = [gt[s] for s, _ in frames]
    return out, n_in, ls_fail, traj, truth


# ------------------------------------------------------------------ mono ----

def sampson(F, x1, x2):
    """Sampson distances (pixels) of matches x1 -> x2 (N x 2) under F (x2^T F x1 = 0)."""
    h1 = np.hstack([x1, np.ones((len(x1), 1))])
    h2 = np.hstack([x2, np.ones((len(x2), 1))])
    Fx1 = h1 @ F.T
    Ftx2 = h2 @ F
    num = np.sum(h2 * Fx1, axis=1)
    return num / np.sqrt(Fx1[:, 0] ** 2 + Fx1[:, 1] ** 2 + Ftx2[:, 0] ** 2 + Ftx2[:, 1] ** 2)


def tangent_basis(d):
    a = np.array([1.0, 0, 0]) if abs(d[0]) < 0.9 else np.array([0, 1.0, 0])
    e1 = np.cross(d, a)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(d, e1)


def run_mono(seq, calib, camera_axes):
    K = np.array(calib["cameras"]["cam0"]["K"])
    Ki = np.linalg.inv(K)
    times = [l.strip() for l in open(os.path.join(seq, "times.txt")) if l.strip()]
    truth = read_kitti_poses(os.path.join(seq, "poses.txt"))
    n = min(len(times), len(truth))
    paths = ["image_0/%06d.png" % i for i in range(n)]
    T = truth[0].copy()
    traj = [T.copy()]
    out = Outputs()
    n_in = []
    ls_fail = 0

    def fmat(w, d):
        R = exp_so3(w).T            # x_k = R x_{k-1} + t
        t = -R @ d
        E = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]]) @ R
        return Ki.T @ E @ Ki

    def refine(w, d, x1, x2, iters):
        """Gauss-Newton on Sampson errors over (w, direction); (w, d, r, J, e1, e2) or None."""
        for it in range(iters + 1):
            e1, e2 = tangent_basis(d)

            def f(p):
                dd = d + p[3] * e1 + p[4] * e2
                return sampson(fmat(w + p[:3], dd / np.linalg.norm(dd)), x1, x2)

            r, J = num_jac(f, np.zeros(5))
            if not (np.all(np.isfinite(r)) and np.all(np.isfinite(J))):
                return None
            if it == iters:
                return w, d, r, J, e1, e2
            try:
                dp = np.linalg.solve(J.T @ J, -J.T @ r)
            except np.linalg.LinAlgError:
                return None
            w = w + dp[:3]
            d = d + dp[3] * e1 + dp[4] * e2
            d /= np.linalg.norm(d)
            if np.linalg.norm(dp) < 1e-10:
                iters = it + 1
        return None

    img_prev = cv2.imread(os.path.join(seq, paths[0]), cv2.IMREAD_GRAYSCALE)
    for k in range(1, n):
        img = cv2.imread(os.path.join(seq, paths[k]), cv2.IMREAD_GRAYSCALE)
        step = float(np.linalg.norm(truth[k][:3, 3] - truth[k - 1][:3, 3]))
        up = LEVEL_UP if camera_axes else T[:3, :3].T @ np.array([0.0, -1.0, 0.0])
        res = None
        reason = ""
        p0 = corners(img_prev, 2000, 8)
        p1, ok = klt(img_prev, img, p0) if len(p0) else (p0, np.zeros(0, bool))
        x1, x2 = p0[ok], p1[ok]
        if len(x1) >= 20:
            E, mask = cv2.findEssentialMat(x1, x2, K, cv2.USAC_MAGSAC, 0.999, 1.0)
            if E is not None and E.shape[0] >= 3:
                npose, R, t, mask2 = cv2.recoverPose(E[:3], x1, x2, K, mask=mask.copy())
                inl = np.flatnonzero(mask2.ravel() > 0)
                if len(inl) >= 15:
                    w, d = log_so3(R.T), -R.T @ t.ravel()
                    d /= np.linalg.norm(d)
                    g = refine(w, d, x1[inl], x2[inl], 10)
                    if g is not None:
                        w, d, r, J, e1, e2 = g
                        B5, _ = bound(r, J)
                        G = np.zeros((6, 5))
                        G[:3, 3], G[:3, 4] = step * e1, step * e2
                        G[3:, :3] = np.eye(3)
                        B6 = G @ B5 @ G.T
                        gl = refine(w, d, x1, x2, 20)
                        if gl is None or gl[1] @ d < math.cos(math.radians(30)):
                            ls_fail += 1
                            delta = np.zeros(3)
                        else:
                            delta = planar_delta(step * gl[1], gl[0], step * d, w, up)
                        res = (step * d, w, planar_cov(w, B6, up), delta)
                        n_in.append(len(inl))
                    else:
                        reason = "refinement failed"
                else:
                    reason = "recoverPose: %d inliers" % len(inl)
            else:
                reason = "no essential matrix"
        else:
            reason = "%d tracks" % len(x1)
        if res is None:
            if out.prev is None:
                res = (np.array([0, 0, step]), np.zeros(3), np.eye(3) * 1e-4, np.zeros(3))
            else:
                t_prev = out.prev[0]
                res = (t_prev / max(np.linalg.norm(t_prev), 1e-12) * step, out.prev[1], out.prev[2], np.zeros(3))
            out.fail.append((paths[k], reason))
        out.add(paths[k], *res)
        T = T @ motion_matrix(res[0], res[1])
        traj.append(T.copy())
        img_prev = img
    with open(os.path.join(seq, "estimate.txt"), "w") as f:
        f.writelines(kitti_line(Tk) for Tk in traj)
    out.write(seq)
    return out, n_in, ls_fail, traj, truth[:n]


def main():
    args = [a for a in sys.argv[1:] if a != "--camera-axes"]
    camera_axes = "--camera-axes" in sys.argv[1:]
    if len(args) != 1:
        sys.exit(__doc__)
    seq = args[0]
    calib = read_calib(seq)
    t0 = time.time()
    if calib["kind"] == "euroc-stereo":
        out, n_in, ls_fail, traj, truth = run_stereo(seq, calib, camera_axes)
    elif calib["kind"] == "kitti-mono":
        out, n_in, ls_fail, traj, truth = run_mono(seq, calib, camera_axes)
    else:
        sys.exit("unknown calib kind %r" % calib["kind"])
    dt = time.time() - t0
    err = [np.linalg.norm(a[:3, 3] - b[:3, 3]) for a, b in zip(traj, truth)]
    print("%s: %d frames, %d motions in %.1f s; %d failed (previous motion used), "
          "%d plain least-squares refinements failed (zero shift)"
          % (seq, len(traj), len(traj) - 1, dt, len(out.fail), ls_fail))
    if n_in:
        print("inliers per motion: median %d, min %d" % (np.median(n_in), min(n_in)))
    print("APE (position, no alignment): mean %.4f m, max %.4f m, last %.4f m"
          % (np.mean(err), np.max(err), err[-1]))
    for fr, why in out.fail[:20]:
        print("  failed: %s (%s)" % (fr, why))


if __name__ == "__main__":
    main()
