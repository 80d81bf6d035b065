"""Writes data-fixtures/kitti00-16, the committed real-data fixture: the first 16
frames of KITTI odometry 00 (left grey camera) from a folder prepare.py and vo.py
made (DEST/kitti00-seq), each frame reduced 4x by area averaging (1241x376 to
310x94, the intrinsics scaled with it), with the truth, the times and vo.py's
estimate, bound and shift of those frames unchanged, and its README (licence and
attribution).
Usage: python experiments/real/make-fixture.py DEST/kitti00-seq data-fixtures/kitti00-16
(needs OpenCV: experiments/real/setup-venv.sh)
"""
import json
import os
import sys

import cv2

N, SCALE = 16, 4
src, out = sys.argv[1], sys.argv[2]
os.makedirs(os.path.join(out, "image_0"), exist_ok=True)
for i in range(N):
    name = "%06d.png" % i
    img = cv2.imread(os.path.join(src, "image_0", name), cv2.IMREAD_GRAYSCALE)
    h, w = img.shape
    small = cv2.resize(img, (w // SCALE, h // SCALE), interpolation=cv2.INTER_AREA)
    cv2.imwrite(os.path.join(out, "image_0", name), small, [cv2.IMWRITE_PNG_COMPRESSION, 9])
for name in ("times.txt", "poses.txt", "estimate.txt"):
    with open(os.path.join(src, name)) as f:
        lines = f.readlines()[:N]
    with open(os.path.join(out, name), "w") as f:
        f.writelines(lines)
names = {"image_0/%06d.png" % i for i in range(1, N)}
for name in ("cramer-rao.csv", "robust-shift.csv"):
    with open(os.path.join(src, name)) as f:
        lines = f.readlines()
    with open(os.path.join(out, name), "w") as f:
        f.writelines([lines[0]] + [l for l in lines[1:] if l.split(",")[0] in names])
calib = json.load(open(os.path.join(src, "calib.json")))
cam = calib["cameras"]["cam0"]
cam["K"] = [[v / SCALE if (r, c) != (2, 2) else v for c, v in enumerate(row)] for r, row in enumerate(cam["K"])]
cam["size"] = [cam["size"][0] // SCALE, cam["size"][1] // SCALE]
with open(os.path.join(out, "calib.json"), "w") as f:
    json.dump(calib, f, indent=1)
    f.write("\n")
