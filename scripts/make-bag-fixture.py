#!/usr/bin/env python3
"""Writes data-fixtures/ros2-bag: a small ROS 2 bag (MCAP storage) made by an
independent writer, the `rosbags` library, and the labels its own computation
gives (expected-labels.csv), which dice's bag reader must reproduce.

A forward-looking optical camera on a robot driving a curve at 10 Hz:
- /camera/image_raw   sensor_msgs/msg/Image, mono8 32×24 (a shifting random texture);
- /truth              geometry_msgs/msg/PoseStamped at the frames' stamps;
- /odom               nav_msgs/msg/Odometry 3 ms later, the truth perturbed;
- /chatter            std_msgs/msg/String (not a pose, for the error messages);
- /camera/yuv         one sensor_msgs/msg/Image in yuv422, an encoding dice does not read;
- /empty              a geometry_msgs/msg/PoseStamped topic without messages.
The labels are the planar motion errors of a forward mount (docs/guide.md, "TUM
RGB-D sequence"), computed here with dense matrices: each trajectory's poses are
projected on a level plane, normal to the up direction u (the truth's: z, REP 103;
the estimate's: R_est,0 R_gt,0ᵀ z), its x axis the first camera's forward axis
R_0 (0, 0, 1) made normal to u, y = u × x; a pose's planar pose is its position's
projection from the first pose's and the heading of its forward axis; the motion
a → b is the SE(2) motion P_a⁻¹ P_b, and e = estimate − truth.

Usage: scripts/make-bag-fixture.sh (installs rosbags and numpy in a venv, runs this).
"""
import math
import shutil
import sys
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

out = Path(sys.argv[1] if len(sys.argv) > 1 else "data-fixtures/ros2-bag")
bag = out / "bag"
shutil.rmtree(out, ignore_errors=True)
out.mkdir(parents=True)
ts = get_typestore(Stores.ROS2_HUMBLE)
Image = ts.types["sensor_msgs/msg/Image"]
Header = ts.types["std_msgs/msg/Header"]
Time = ts.types["builtin_interfaces/msg/Time"]
PoseStamped = ts.types["geometry_msgs/msg/PoseStamped"]
Pose = ts.types["geometry_msgs/msg/Pose"]
Point = ts.types["geometry_msgs/msg/Point"]
Quaternion = ts.types["geometry_msgs/msg/Quaternion"]
Odometry = ts.types["nav_msgs/msg/Odometry"]
PoseWithCovariance = ts.types["geometry_msgs/msg/PoseWithCovariance"]
TwistWithCovariance = ts.types["geometry_msgs/msg/TwistWithCovariance"]
Twist = ts.types["geometry_msgs/msg/Twist"]
Vector3 = ts.types["geometry_msgs/msg/Vector3"]
String = ts.types["std_msgs/msg/String"]

rng = np.random.default_rng(0)
n = 16
texture = (rng.random((24, 64)) * 255).astype(np.uint8)
# The camera's axes in the robot's ground axes (forward, left, up), as columns: camera x
# (right) = −left, y (down) = −up, z = forward.
C = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def quat(r):
    """(x, y, z, w) of a rotation matrix (Shepperd's method)."""
    w = math.sqrt(max(0.0, 1.0 + r[0, 0] + r[1, 1] + r[2, 2])) / 2
    x = math.copysign(math.sqrt(max(0.0, 1.0 + r[0, 0] - r[1, 1] - r[2, 2])) / 2, r[2, 1] - r[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1.0 - r[0, 0] + r[1, 1] - r[2, 2])) / 2, r[0, 2] - r[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1.0 - r[0, 0] - r[1, 1] + r[2, 2])) / 2, r[1, 0] - r[0, 1])
    q = np.array([x, y, z, w])
    return q / np.linalg.norm(q)


def rot(q):
    x, y, z, w = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


truth, estimate = [], []
for k in range(n + 1):
    yaw = 0.05 * k
    p = np.array([0.1 * k * math.cos(0.02 * k), 0.1 * k * math.sin(0.02 * k), 0.3])
    # A little pitch wobble, as a real robot's camera has.
    r = rz(yaw) @ rx(0.01 * math.sin(k)) @ C
    truth.append((p, quat(r)))
    pe = p + rng.normal(0, 0.002, 3)
    re = r @ rz(rng.normal(0, 0.003)) @ rx(rng.normal(0, 0.002))
    estimate.append((pe, quat(re)))


def header(t):
    sec = int(math.floor(t))
    return Header(stamp=Time(sec=sec, nanosec=int(round((t - sec) * 1e9))), frame_id="map")


def stamp(k):
    return 1700000000 + 0.1 * k


with Writer(bag, version=8, storage_plugin=StoragePlugin.MCAP) as w:
    cam = w.add_connection("/camera/image_raw", Image.__msgtype__, typestore=ts)
    gt = w.add_connection("/truth", PoseStamped.__msgtype__, typestore=ts)
    od = w.add_connection("/odom", Odometry.__msgtype__, typestore=ts)
    ch = w.add_connection("/chatter", String.__msgtype__, typestore=ts)
    yuv = w.add_connection("/camera/yuv", Image.__msgtype__, typestore=ts)
    w.add_connection("/empty", PoseStamped.__msgtype__, typestore=ts)
    odd = Image(header=header(stamp(0)), height=2, width=2, encoding="yuv422", is_bigendian=0, step=4,
                data=np.zeros(8, dtype=np.uint8))
    w.write(yuv, int(round(stamp(0) * 1e9)), ts.serialize_cdr(odd, Image.__msgtype__))
    for k in range(n + 1):
        t = stamp(k)
        ns = int(round(t * 1e9))
        frame = np.ascontiguousarray(texture[:, 2 * k % 32: 2 * k % 32 + 32])
        img = Image(header=header(t), height=24, width=32, encoding="mono8", is_bigendian=0, step=32,
                    data=frame.reshape(-1))
        w.write(cam, ns, ts.serialize_cdr(img, Image.__msgtype__))
        (p, q) = truth[k]
        pose = Pose(position=Point(x=p[0], y=p[1], z=p[2]), orientation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]))
        w.write(gt, ns, ts.serialize_cdr(PoseStamped(header=header(t), pose=pose), PoseStamped.__msgtype__))
        (p, q) = estimate[k]
        pose = Pose(position=Point(x=p[0], y=p[1], z=p[2]), orientation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]))
        odom = Odometry(header=header(t + 0.003), child_frame_id="base_link",
                        pose=PoseWithCovariance(pose=pose, covariance=np.zeros(36)),
                        twist=TwistWithCovariance(twist=Twist(linear=Vector3(x=0, y=0, z=0), angular=Vector3(x=0, y=0, z=0)),
                                                  covariance=np.zeros(36)))
        w.write(od, ns + 3_000_000, ts.serialize_cdr(odom, Odometry.__msgtype__))
        if k % 4 == 0:
            w.write(ch, ns, ts.serialize_cdr(String(data=f"frame {k}"), String.__msgtype__))


def level(first, up):
    """The planar pose function of the level plane normal to `up` of a trajectory starting at `first`."""
    p0, r0 = first[0], rot(first[1])
    u = up / np.linalg.norm(up)
    f0 = r0 @ np.array([0.0, 0.0, 1.0])
    x = f0 - u * (u @ f0)
    x /= np.linalg.norm(x)
    y = np.cross(u, x)

    def planar_pose(pose):
        p, r = pose[0], rot(pose[1])
        f = r @ np.array([0.0, 0.0, 1.0])
        return np.array([x @ (p - p0), y @ (p - p0), math.atan2(y @ f, x @ f)])

    return planar_pose


def motion(pa, pb):
    """The SE(2) motion from planar pose pa to pb, in pa's axes."""
    c, s = math.cos(pa[2]), math.sin(pa[2])
    d = pb[:2] - pa[:2]
    return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], pb[2] - pa[2]])


up = np.array([0.0, 0.0, 1.0])
on_truth = level(truth[0], up)
on_estimate = level(estimate[0], rot(estimate[0][1]) @ rot(truth[0][1]).T @ up)


def planar(on, a, b):
    """Planar motion a → b of a forward camera in a level plane, from the poses as written."""
    return motion(on(a), on(b))


with open(out / "expected-labels.csv", "w") as f:
    f.write("frame,e0,e1,e2\n")
    for k in range(1, n + 1):
        e = planar(on_estimate, estimate[k - 1], estimate[k]) - planar(on_truth, truth[k - 1], truth[k])
        e[2] = (e[2] + math.pi) % (2 * math.pi) - math.pi
        f.write(f"frames/{k:06d}.png,{float(e[0])!r},{float(e[1])!r},{float(e[2])!r}\n")
print(f"wrote {bag} and {out / 'expected-labels.csv'}")
