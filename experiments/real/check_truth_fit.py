#!/usr/bin/env python3
"""How well do the truth's and the estimate's frame-to-frame motions fit the images?

  check_truth_fit.py SEQ [MIN_STEP_M]

For each motion k-1 -> k whose true step is at least MIN_STEP_M (default
0.005 m; the epipolar geometry of a motion without translation is undefined),
Shi-Tomasi corners of frame k-1 are tracked by KLT into frame k (as vo.py does;
EuRoC: cam0, points undistorted) and the Sampson distance (pixels) of each
match is taken under the truth's relative motion and under the estimate's.
Printed: the medians over motions of each motion's median distance, and in how
many motions the truth's median is the larger. The estimate was fitted to
matches like these (KITTI: to the same matches' Sampson errors) and the truth
was not, so the truth fitting somewhat worse is expected from the noise alone;
a truth median several times the estimate's says that the truth's motion
disagrees with the images by more than the matches' noise, and so that the
labels e = estimate - truth hold errors of the truth as well as the odometry's.
"""
import os
import sys

import cv2
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import vo  # noqa: E402
from geom import read_calib, read_rgb  # noqa: E402
from summarize import trajectories  # noqa: E402


def fmat(T_rel, K):
    """F with x_k^T F x_{k-1} = 0 for the motion T_rel (camera k in camera k-1's frame)."""
    R = T_rel[:3, :3].T
    t = -R @ T_rel[:3, 3]
    E = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]]) @ R
    Ki = np.linalg.inv(K)
    return Ki.T @ E @ Ki


def main():
    seq = sys.argv[1]
    min_step = float(sys.argv[2]) if len(sys.argv) > 2 else 0.005
    calib = read_calib(seq)
    cam = calib["cameras"]["cam0"]
    K, D = np.array(cam["K"]), np.array(cam["D"])
    if calib["kind"] == "kitti-mono":
        paths = ["image_0/%06d.png" % i for i in range(len(trajectories(seq)[1]))]
    else:
        paths = [p for _, p in read_rgb(seq)]
    est, gt = trajectories(seq)
    med_t, med_e = [], []
    prev = cv2.imread(os.path.join(seq, paths[0]), cv2.IMREAD_GRAYSCALE)
    for k in range(1, len(paths)):
        img = cv2.imread(os.path.join(seq, paths[k]), cv2.IMREAD_GRAYSCALE)
        Tt = np.linalg.inv(gt[k - 1]) @ gt[k]
        Te = np.linalg.inv(est[k - 1]) @ est[k]
        if np.linalg.norm(Tt[:3, 3]) >= min_step:
            p0 = vo.corners(prev, 2000, 8)
            p1, ok = vo.klt(prev, img, p0)
            x1, x2 = p0[ok], p1[ok]
            if np.any(D):
                x1 = cv2.undistortPoints(x1.reshape(-1, 1, 2), K, D, P=K).reshape(-1, 2)
                x2 = cv2.undistortPoints(x2.reshape(-1, 1, 2), K, D, P=K).reshape(-1, 2)
            if len(x1) >= 20:
                med_t.append(np.median(np.abs(vo.sampson(fmat(Tt, K), x1, x2))))
                med_e.append(np.median(np.abs(vo.sampson(fmat(Te, K), x1, x2))))
        prev = img
    med_t, med_e = np.array(med_t), np.array(med_e)
    print("%s: %d motions with a true step of %.3f m or more" % (seq, len(med_t), min_step))
    print("  median Sampson distance (px), median over motions: truth %.3f, estimate %.3f; "
          "truth's larger in %d of %d motions"
          % (np.median(med_t), np.median(med_e), int(np.sum(med_t > med_e)), len(med_t)))


if __name__ == "__main__":
    main()
