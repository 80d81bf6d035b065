#!/usr/bin/env python3
"""Labels and accuracy of vo.py's estimate on prepared sequences.

  summarize.py DICE SEQ...

Per sequence: `DICE labels --data SEQ` (the planar errors e0 forward, e1 left
(m), e2 yaw (rad) of each motion, estimate minus truth, in dice's level plane),
their mean, standard deviation and largest |e| per component; the estimate's
APE (position error per frame, no alignment: the estimate starts at the truth's
first pose); the truth's path length; and, matched by frame, how the bound in
cramer-rao.csv and the shift in robust-shift.csv compare with the labels
(mean e^T B^-1 e / 3, which is 1 for a calibrated covariance; and the
correlation of e and delta per component). Last, the labels recomputed with
geom.planar (the map vo.py uses for B and delta: each trajectory's motion in
the level plane of its own earlier pose) and their largest difference from
dice's.
"""
import csv
import io
import os
import subprocess
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from geom import log_so3, planar, read_calib, read_kitti_poses, read_rgb, read_tum, wrap  # noqa: E402


def trajectories(seq):
    if read_calib(seq)["kind"] == "kitti-mono":
        return read_kitti_poses(os.path.join(seq, "estimate.txt")), read_kitti_poses(os.path.join(seq, "poses.txt"))
    est = dict(read_tum(os.path.join(seq, "estimate.txt")))
    gt = dict(read_tum(os.path.join(seq, "groundtruth.txt")))
    stamps = [s for s, _ in read_rgb(seq)]
    return [est[s] for s in stamps], [gt[s] for s in stamps]


def read_rows(path, cols):
    out = {}
    with open(path) as f:
        for row in csv.DictReader(f):
            out[row["frame"]] = np.array([float(row[c]) for c in cols])
    return out


def main():
    dice, seqs = sys.argv[1], sys.argv[2:]
    for seq in seqs:
        text = subprocess.run([dice, "labels", "--data", seq], check=True, capture_output=True, text=True).stdout
        rows = list(csv.DictReader(io.StringIO(text)))
        e = np.array([[float(r["e0"]), float(r["e1"]), float(r["e2"])] for r in rows])
        frames = [r["frame"] for r in rows]
        print("== %s: %d labels from `dice labels`" % (seq, len(e)))
        print("%-14s %12s %12s %12s" % ("component", "mean", "std", "max |e|"))
        for k, name in enumerate(("e0 forward m", "e1 left m", "e2 yaw rad")):
            print("%-14s %12.3e %12.3e %12.3e" % (name, e[:, k].mean(), e[:, k].std(), np.abs(e[:, k]).max()))
        est, gt = trajectories(seq)
        steps = np.array([np.linalg.norm(gt[k][:3, 3] - gt[k - 1][:3, 3]) for k in range(1, len(gt))])
        for name, sel in (("true step >= 5 mm", steps >= 0.005), ("true step < 5 mm", steps < 0.005)):
            if sel.any() and len(steps) == len(e):
                print("  %d motions with %s: std %s, max |e| %s" % (
                    sel.sum(), name, " ".join("%.3e" % v for v in e[sel].std(axis=0)),
                    " ".join("%.3e" % v for v in np.abs(e[sel]).max(axis=0))))
        err = np.array([np.linalg.norm(a[:3, 3] - b[:3, 3]) for a, b in zip(est, gt)])
        length = sum(np.linalg.norm(gt[i + 1][:3, 3] - gt[i][:3, 3]) for i in range(len(gt) - 1))
        print("APE position, no alignment, %d frames: mean %.4f m, median %.4f m, max %.4f m, last %.4f m"
              " (truth's path %.2f m)" % (len(err), err.mean(), np.median(err), err.max(), err[-1], length))
        cr = read_rows(os.path.join(seq, "cramer-rao.csv"),
                       ["cov_0_0", "cov_0_1", "cov_0_2", "cov_1_1", "cov_1_2", "cov_2_2"])
        sh = read_rows(os.path.join(seq, "robust-shift.csv"), ["d0", "d1", "d2"])
        idx = [i for i, f in enumerate(frames) if f in cr and f in sh]
        nees = []
        for i in idx:
            c = cr[frames[i]]
            B = np.array([[c[0], c[1], c[2]], [c[1], c[3], c[4]], [c[2], c[4], c[5]]])
            nees.append(e[i] @ np.linalg.solve(B, e[i]) / 3)
        d = np.array([sh[frames[i]] for i in idx])
        ei = e[idx]
        corr = [np.corrcoef(ei[:, k], d[:, k])[0, 1] for k in range(3)]
        print("cramer-rao.csv / robust-shift.csv rows matched to labels: %d of %d; "
              "mean e^T B^-1 e / 3 = %.1f (median %.1f); corr(e, delta) per component: %s"
              % (len(idx), len(e), np.mean(nees), np.median(nees), ", ".join("%.2f" % c for c in corr)))
        up = np.array([0.0, -1.0, 0.0]) if read_calib(seq)["kind"] == "kitti-mono" else np.array([0.0, 0.0, 1.0])
        mine = []
        for k in range(1, len(est)):
            z = []
            for traj in (est, gt):
                T = np.linalg.inv(traj[k - 1]) @ traj[k]
                z.append(planar(T[:3, 3], log_so3(T[:3, :3]), traj[k - 1][:3, :3].T @ up))
            d = z[0] - z[1]
            d[2] = wrap(d[2])
            mine.append(d)
        print("labels by geom.planar vs dice's: largest difference %.1e" % np.abs(np.array(mine) - e).max())
        print()


if __name__ == "__main__":
    main()
