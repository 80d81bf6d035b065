"""Writes a TUM sequence whose odometry is the robust re-estimate z_robust = z − δ.

Usage: robust_estimate.py TUM OUT. TUM is a simulated loop's tum/ folder (`dice simulate vo`):
rgb.txt, groundtruth.txt, estimate.txt (the measured motions z chained from the first true
pose) and robust-shift.csv (δ = z − z_robust per frame, keyed by rgb/ name). OUT gets the same
rgb.txt and groundtruth.txt, rgb/ hard-linked, and an estimate.txt chaining z − δ instead of z:
each motion z is read back from the estimate as the SE(2) relative pose of consecutive poses,
and chaining the read-back motions is checked to give the estimate again (1e-7 m, rad).
"""
import math
import os
import shutil
import sys

import numpy as np

tum, out = sys.argv[1:3]


def read_poses(path):
    rows = [l.split() for l in open(path) if l.strip() and not l.startswith("#")]
    # q = (0, 0, sin ψ/2, cos ψ/2): a yaw about z (tum::planar_pose_line).
    return [r[0] for r in rows], np.array([[float(r[1]), float(r[2]), 2 * math.atan2(float(r[6]), float(r[7]))] for r in rows])


def relative(a, b):
    c, s = math.cos(a[2]), math.sin(a[2])
    d = b[:2] - a[:2]
    yaw = math.remainder(b[2] - a[2], 2 * math.pi)
    return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], yaw])


def compose(a, m):
    c, s = math.cos(a[2]), math.sin(a[2])
    return np.array([a[0] + c * m[0] - s * m[1], a[1] + s * m[0] + c * m[1], a[2] + m[2]])


def chain(first, motions):
    poses = [first]
    for m in motions:
        poses.append(compose(poses[-1], m))
    return np.array(poses)


stamps, est = read_poses(f"{tum}/estimate.txt")
z = [relative(est[k - 1], est[k]) for k in range(1, len(est))]
back = chain(est[0], z)
gap = np.abs(back[:, :2] - est[:, :2]).max()
yaw_gap = np.abs(np.remainder(back[:, 2] - est[:, 2] + math.pi, 2 * math.pi) - math.pi).max()
if max(gap, yaw_gap) > 1e-7:
    sys.exit(f"{tum}/estimate.txt: its motions chained again miss it by {gap:.3g} m, {yaw_gap:.3g} rad")
frames = [l.split()[1] for l in open(f"{tum}/rgb.txt") if l.strip() and not l.startswith("#")]
shift_rows = [l.strip().split(",") for l in open(f"{tum}/robust-shift.csv")][1:]
shift = {r[0]: np.array([float(v) for v in r[1:4]]) for r in shift_rows}
if len(frames) != len(est) or any(f not in shift for f in frames[1:]):
    sys.exit(f"{tum}: rgb.txt, estimate.txt and robust-shift.csv do not name the same frames")
robust = chain(est[0], [z[k - 1] - shift[frames[k]] for k in range(1, len(est))])
os.makedirs(out, exist_ok=True)
for f in ("rgb.txt", "groundtruth.txt"):
    shutil.copy(f"{tum}/{f}", f"{out}/{f}")
if not os.path.exists(f"{out}/rgb"):  # hard links: dice refuses a frame that leaves its folder by a link
    shutil.copytree(f"{tum}/rgb", f"{out}/rgb", copy_function=os.link)
with open(f"{out}/estimate.txt", "w") as f:
    f.write("# timestamp tx ty tz qx qy qz qw\n")
    for t, (x, y, yaw) in zip(stamps, robust):
        f.write(f"{t} {x:.9f} {y:.9f} 0 0 0 {math.sin(yaw / 2):.12f} {math.cos(yaw / 2):.12f}\n")
