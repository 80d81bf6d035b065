#!/usr/bin/env python3
"""Write a sequence folder that dice reads, from the data as published.

  prepare.py euroc EUROC_DIR GT_FILE OUT [--copy]
      EUROC_DIR holds cam0/ and cam1/ (each data/*.png, sensor.yaml), as in a
      EuRoC `mav0/` folder or the MachineHall01_reduced folder; GT_FILE is
      ORB_SLAM3's evaluation/Ground_truth/EuRoC_left_cam/MH01_GT.txt.
  prepare.py kitti KITTI_DIR OUT [--copy]
      KITTI_DIR holds image_0/NNNNNN.png, times.txt and poses.txt (the truth,
      12 numbers a line).

EuRoC -> a TUM folder: OUT/rgb.txt (`seconds cam0/NAME.png`, seconds written
exactly from the nanosecond name), OUT/cam0/ and OUT/cam1/ (hard links to the
PNGs, or copies with --copy), OUT/groundtruth.txt (`t tx ty tz qx qy qz qw`,
world from camera) and OUT/calib.json. Only the stamps whose cam0 PNG exists are
used (a reduced data.csv lists more) and the truth is written for those frames,
whose stamps the truth file lists exactly (matched as strings, the integer part
of its nanoseconds). The truth rows `ts tx ty tz a b c d` are read as
check_euroc_gt.py found: (a b c d) = (qw qx qy qz) of the world-to-camera
rotation, so world-from-camera R = its transpose, and (tx ty tz) = the camera
centre in the world (results/euroc-gt-check.txt).

KITTI -> a KITTI folder: OUT/image_0/ (hard links or copies), times.txt,
poses.txt (copied) and calib.json (the left grey camera's K from KITTI_DIR/calib.txt's
P0, or without one that of sequences 00-02; the image size from the first PNG).

calib.json: {"kind", "cameras": {"cam0": {"K", "D", "size"}, ...},
"T_cam1_cam0" (EuRoC: the 4x4 taking cam0 coordinates to cam1 coordinates,
T_BS1^-1 T_BS0 of the two sensor.yaml)}.
"""
import json
import os
import shutil
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from check_euroc_gt import read_sensor_yaml  # noqa: E402
from geom import ns_to_seconds, quat_to_R, read_kitti_poses, tum_line  # noqa: E402

KITTI_P0 = (718.856, 718.856, 607.1928, 185.2157)  # sequences 00-02's calib.txt P0


def read_p0(src):
    """(fx, fy, cx, cy) of KITTI_DIR/calib.txt's P0, or sequences 00-02's without the file."""
    path = os.path.join(src, "calib.txt")
    if not os.path.exists(path):
        return KITTI_P0
    for l in open(path):
        if l.startswith("P0:"):
            P = np.array([float(v) for v in l.split()[1:13]]).reshape(3, 4)
            return P[0, 0], P[1, 1], P[0, 2], P[1, 2]
    sys.exit("no P0 in %s" % path)


def png_size(path):
    """(width, height) from a PNG's IHDR."""
    with open(path, "rb") as f:
        h = f.read(24)
    if h[:8] != b"\x89PNG\r\n\x1a\n":
        sys.exit("%s: not a PNG" % path)
    return int.from_bytes(h[16:20], "big"), int.from_bytes(h[20:24], "big")


def link(src, dst, copy):
    """A hard link to SRC (a copy with --copy, or where SRC is on another file system).
    Not a symbolic link: dice refuses frames that resolve outside the data set's folder."""
    if os.path.lexists(dst):
        os.remove(dst)
    if not copy:
        try:
            os.link(src, dst)
            return
        except OSError:
            pass
    shutil.copyfile(src, dst)


def prepare_euroc(src, gt_path, out, copy):
    cams = {}
    for cam in ("cam0", "cam1"):
        T, K, D = read_sensor_yaml(os.path.join(src, cam, "sensor.yaml"))
        cams[cam] = (T, K, D)
    names0 = sorted(f[:-4] for f in os.listdir(os.path.join(src, "cam0", "data")) if f.endswith(".png"))
    names1 = set(f[:-4] for f in os.listdir(os.path.join(src, "cam1", "data")) if f.endswith(".png"))
    gt = {}
    for line in open(gt_path):
        s = line.split()
        if not s or s[0].startswith("#"):
            continue
        gt[s[0].split(".")[0]] = [float(v) for v in s[1:8]]
    names = [n for n in names0 if n in names1 and n in gt]
    dropped = len(names0) - len(names)
    os.makedirs(out, exist_ok=True)
    for cam in ("cam0", "cam1"):
        os.makedirs(os.path.join(out, cam), exist_ok=True)
        for n in names:
            link(os.path.join(src, cam, "data", n + ".png"), os.path.join(out, cam, n + ".png"), copy)
    with open(os.path.join(out, "rgb.txt"), "w") as f:
        f.write("# EuRoC cam0, from %s\n# timestamp filename\n" % os.path.abspath(src))
        for n in names:
            f.write("%s cam0/%s.png\n" % (ns_to_seconds(n), n))
    with open(os.path.join(out, "groundtruth.txt"), "w") as f:
        f.write("# left camera truth from %s, read as (qw qx qy qz) of world-to-camera\n"
                "# timestamp tx ty tz qx qy qz qw (world from camera)\n" % os.path.basename(gt_path))
        for n in names:
            tx, ty, tz, a, b, c, d = gt[n]
            T = np.eye(4)
            T[:3, :3] = quat_to_R(a, b, c, d).T
            T[:3, 3] = (tx, ty, tz)
            f.write(tum_line(ns_to_seconds(n), T))
    T0, K0, D0 = cams["cam0"]
    T1, K1, D1 = cams["cam1"]
    T10 = np.linalg.inv(T1) @ T0
    calib = {
        "kind": "euroc-stereo",
        "cameras": {c: {"K": cams[c][1].tolist(), "D": cams[c][2].tolist(), "size": [752, 480],
                        "T_BS": cams[c][0].tolist()} for c in ("cam0", "cam1")},
        "T_cam1_cam0": T10.tolist(),
        "baseline_m": float(np.linalg.norm(T10[:3, 3])),
    }
    with open(os.path.join(out, "calib.json"), "w") as f:
        json.dump(calib, f, indent=1)
    print("euroc: %d frames written to %s (%d cam0 PNGs without a cam1 image or truth row dropped); "
          "baseline %.4f m" % (len(names), out, dropped, calib["baseline_m"]))


def prepare_kitti(src, out, copy):
    times = [l.strip() for l in open(os.path.join(src, "times.txt")) if l.strip()]
    poses = read_kitti_poses(os.path.join(src, "poses.txt"))
    n = min(len(times), len(poses))
    imgs = sorted(f for f in os.listdir(os.path.join(src, "image_0")) if f.endswith(".png"))
    n = min(n, len(imgs))
    for i in range(n):
        assert imgs[i] == "%06d.png" % i, imgs[i]
    os.makedirs(os.path.join(out, "image_0"), exist_ok=True)
    for i in range(n):
        link(os.path.join(src, "image_0", imgs[i]), os.path.join(out, "image_0", imgs[i]), copy)
    with open(os.path.join(out, "times.txt"), "w") as f:
        f.writelines(t + "\n" for t in times[:n])
    pose_lines = [l.strip() for l in open(os.path.join(src, "poses.txt")) if l.strip()]
    with open(os.path.join(out, "poses.txt"), "w") as f:
        f.writelines(l + "\n" for l in pose_lines[:n])
    fx, fy, cx, cy = read_p0(src)
    w, h = png_size(os.path.join(src, "image_0", imgs[0]))
    calib = {"kind": "kitti-mono",
             "cameras": {"cam0": {"K": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], "D": [0, 0, 0, 0],
                                  "size": [w, h]}}}
    with open(os.path.join(out, "calib.json"), "w") as f:
        json.dump(calib, f, indent=1)
    print("kitti: %d frames written to %s (times %d, poses %d, images %d)"
          % (n, out, len(times), len(poses), len(imgs)))


def main():
    args = [a for a in sys.argv[1:] if a != "--copy"]
    copy = "--copy" in sys.argv[1:]
    if len(args) == 4 and args[0] == "euroc":
        prepare_euroc(args[1], args[2], args[3], copy)
    elif len(args) == 3 and args[0] == "kitti":
        prepare_kitti(args[1], args[2], copy)
    else:
        sys.exit(__doc__)


if __name__ == "__main__":
    main()
