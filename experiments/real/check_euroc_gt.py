#!/usr/bin/env python3
"""Which convention does MH01_GT.txt (ORB_SLAM3's EuRoC left-camera truth) use?

Rows: `ts_ns tx ty tz a b c d`. The four numbers are a quaternion whose order
and direction are not documented. For 17 pairs of cam0 frames 8 apart, the relative
motion is measured from the images (ORB matches on
undistorted points, essential matrix by RANSAC, recoverPose) and compared with
the motion each of four readings implies. The pairs are spread evenly over those
whose true baseline is 2 cm or more (MH01 reduced is still from frame ~300 on,
and a pair without parallax has no essential matrix; any position reading
gives the same baselines). The readings:
  order    {a b c d = qw qx qy qz,  a b c d = qx qy qz qw}
  rotation {world-to-camera (R_wc = R^T), camera-to-world (R_wc = R)}
with (tx, ty, tz) the camera centre in the world in all four. Printed per
reading: the median over pairs of the angle of R_img^T R_gt (deg) and of the
angle between the translation directions (deg, only pairs whose true baseline
is at least 5 cm, since the direction of a shorter one is noise).

usage: check_euroc_gt.py CAM0_DIR GT_FILE   (CAM0_DIR holds sensor.yaml, data/)
"""
import math
import os
import re
import sys

import cv2
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from geom import quat_to_R, rot_angle_deg  # noqa: E402

STEP = 8
PAIRS = 17
MIN_BASELINE = 0.05


def read_sensor_yaml(path):
    text = open(path).read()

    def nums(key):
        m = re.search(key + r"\s*:\s*\[([^\]]*)\]", text)
        return [float(x) for x in m.group(1).replace("\n", " ").split(",")]

    T = np.array(nums("data")).reshape(4, 4)
    fu, fv, cu, cv = nums("intrinsics")
    K = np.array([[fu, 0, cu], [0, fv, cv], [0, 0, 1.0]])
    D = np.array(nums("distortion_coefficients"))
    return T, K, D


def readings(row):
    a, b, c, d = row
    out = {}
    for order, (w, x, y, z) in (("qw qx qy qz", (a, b, c, d)), ("qx qy qz qw", (d, a, b, c))):
        R = quat_to_R(w, x, y, z)
        out[order + ", world-to-camera"] = R.T  # R_wc
        out[order + ", camera-to-world"] = R
    return out


def image_motion(img_i, img_j, K, D, orb):
    """(R, t unit, inliers) with x_j = R x_i + t, from the images."""
    ki, di = orb.detectAndCompute(img_i, None)
    kj, dj = orb.detectAndCompute(img_j, None)
    m = cv2.BFMatcher(cv2.NORM_HAMMING).knnMatch(di, dj, k=2)
    good = [p[0] for p in m if len(p) == 2 and p[0].distance < 0.75 * p[1].distance]
    pi = np.float64([ki[g.queryIdx].pt for g in good]).reshape(-1, 1, 2)
    pj = np.float64([kj[g.trainIdx].pt for g in good]).reshape(-1, 1, 2)
    ni = cv2.undistortPoints(pi, K, D).reshape(-1, 2)
    nj = cv2.undistortPoints(pj, K, D).reshape(-1, 2)
    f = K[0, 0]
    E, mask = cv2.findEssentialMat(ni, nj, np.eye(3), cv2.RANSAC, 0.999, 1.0 / f)
    E = E[:3]
    n, R, t, mask2 = cv2.recoverPose(E, ni, nj, np.eye(3), mask=mask)
    return R, t.reshape(3), int(n), len(good)


def main():
    cam0, gt_path = sys.argv[1], sys.argv[2]
    _, K, D = read_sensor_yaml(os.path.join(cam0, "sensor.yaml"))
    names = sorted(f[:-4] for f in os.listdir(os.path.join(cam0, "data")) if f.endswith(".png"))
    gt = {}
    for line in open(gt_path):
        s = line.split()
        if not s or s[0].startswith("#"):
            continue
        gt[s[0].split(".")[0]] = np.array([float(v) for v in s[1:8]])
    names = [n for n in names if n in gt]
    # pairs over the frames where the camera moves (a pair without parallax has
    # no essential matrix): starts whose true baseline is at least 2 cm
    moving = [i for i in range(len(names) - STEP)
              if np.linalg.norm(gt[names[i + STEP]][:3] - gt[names[i]][:3]) >= 0.02]
    print("%d frames; %d of the %d pairs %d apart have a true baseline of 2 cm or more (frames %d..%d)"
          % (len(names), len(moving), len(names) - STEP, STEP, moving[0], moving[-1] + STEP))
    starts = [moving[k] for k in np.linspace(0, len(moving) - 1, PAIRS).round().astype(int)]
    cv2.setNumThreads(2)
    orb = cv2.ORB_create(3000)
    keys = list(readings(gt[names[0]][3:]).keys())
    rot = {k: [] for k in keys}
    tra = {k: [] for k in keys}
    print("%d pairs of cam0 frames %d apart (20 Hz: %.2f s), ORB + essential matrix on undistorted points"
          % (len(starts), STEP, STEP / 20))
    print("%5s %5s %9s %8s %8s  %s" % ("i", "j", "baseline", "inliers", "matches",
                                       "rot deg / dir deg per reading (order as the table)"))
    failed = 0
    for i in starts:
        j = i + STEP
        gi, gj = gt[names[i]], gt[names[j]]
        img_i = cv2.imread(os.path.join(cam0, "data", names[i] + ".png"), cv2.IMREAD_GRAYSCALE)
        img_j = cv2.imread(os.path.join(cam0, "data", names[j] + ".png"), cv2.IMREAD_GRAYSCALE)
        try:
            R_img, t_img, n_in, n_m = image_motion(img_i, img_j, K, D, orb)
        except cv2.error as err:
            failed += 1
            print("%5d %5d  failed: %s" % (i, j, str(err).strip().splitlines()[-1][:60]))
            continue
        ci, cj = gi[:3], gj[:3]
        base = float(np.linalg.norm(cj - ci))
        ri, rj = readings(gi[3:]), readings(gj[3:])
        cells = []
        for k in keys:
            Rwi, Rwj = ri[k], rj[k]
            R_pred = Rwj.T @ Rwi              # x_j = R x_i + t
            t_pred = Rwj.T @ (ci - cj)
            dr = rot_angle_deg(R_img.T @ R_pred)
            dt = math.degrees(math.acos(max(-1, min(1, t_img @ t_pred / np.linalg.norm(t_pred)))))
            rot[k].append(dr)
            if base >= MIN_BASELINE:
                tra[k].append(dt)
            cells.append("%6.2f/%6.1f" % (dr, dt))
        print("%5d %5d %8.3fm %8d %8d  %s" % (i, j, base, n_in, n_m, " ".join(cells)))
    print()
    print("%-32s %22s %26s" % ("reading", "median rotation (deg)", "median direction (deg)"))
    for k in keys:
        print("%-32s %22.2f %26.1f" % (k, np.median(rot[k]), np.median(tra[k]) if tra[k] else float("nan")))
    print("(rotation: %d of %d pairs, %d failed to give a motion)" % (len(rot[keys[0]]), len(starts), failed))
    print("(direction: %d of %d pairs with a true baseline of at least %.2f m)"
          % (len(tra[keys[0]]), len(starts), MIN_BASELINE))
    best = min(keys, key=lambda k: np.median(rot[k]))
    Rwc = readings(gt[names[0]][3:])[best]
    print("\nbest: %s; under it the first frame's camera axes in the world:" % best)
    for ax, v in zip("xyz", Rwc.T):
        print("  camera %s = (%+.3f, %+.3f, %+.3f)" % (ax, *v))


if __name__ == "__main__":
    main()
