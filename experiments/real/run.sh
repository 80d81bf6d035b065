#!/usr/bin/env bash
# The whole of experiments/real/: the EuRoC truth's convention check, both
# sequences prepared for dice, the VO run on them, and the summary.
#
#   experiments/real/run.sh EUROC_DIR MH01_GT KITTI_DIR DEST
#
# EUROC_DIR: cam0/ and cam1/ of EuRoC MH_01_easy (MachineHall01_reduced or mav0);
# MH01_GT: ORB_SLAM3's evaluation/Ground_truth/EuRoC_left_cam/MH01_GT.txt;
# KITTI_DIR: image_0/, times.txt, poses.txt of KITTI odometry 00.
# Writes DEST/euroc-mh01, DEST/euroc-mh01-6dof and DEST/kitti00-seq, and experiments/real/results/
# euroc-gt-check.txt and vo-summary.txt. DICE=path of the dice binary (default
# target/release/dice; the labels part is skipped without one), VENV as in setup-venv.sh.
# Run from the repository root.
set -euo pipefail
[[ $# -eq 4 ]] || { sed -n 2,13p "$0"; exit 2; }
euroc=$1 gt=$2 kitti=$3 dest=$4
here=experiments/real
dice=${DICE:-target/release/dice}
py=$("$here/setup-venv.sh")
mkdir -p "$here/results"

timed() {  # timed LABEL CMD...: runs CMD, prints its wall time to stderr
    local t0 t1
    t0=$(date +%s%N)
    "${@:2}"
    t1=$(date +%s%N)
    echo "$1: $(( (t1 - t0) / 1000000 )) ms wall" >&2
}

timed "convention check" "$py" "$here/check_euroc_gt.py" "$euroc/cam0" "$gt" > "$here/results/euroc-gt-check.txt"
tail -12 "$here/results/euroc-gt-check.txt"
timed "prepare euroc" "$py" "$here/prepare.py" euroc "$euroc" "$gt" "$dest/euroc-mh01"
timed "prepare kitti" "$py" "$here/prepare.py" kitti "$kitti" "$dest/kitti00-seq"
{
    echo "# experiments/real/run.sh on $(date -u +%Y-%m-%d), $(nproc) cores, OpenCV threads 2"
    for seq in "$dest/euroc-mh01" "$dest/kitti00-seq"; do
        t0=$(date +%s%N)
        "$py" "$here/vo.py" "$seq"
        t1=$(date +%s%N)
        echo "vo.py wall time, with the start-up: $(( (t1 - t0) / 1000000 )) ms"
        echo
    done
    if [[ -x "$dice" ]]; then
        "$py" "$here/summarize.py" "$dice" "$dest/euroc-mh01" "$dest/kitti00-seq"
        echo "\$ $dice labels --data $dest/euroc-mh01 | head -3"
        "$dice" labels --data "$dest/euroc-mh01" | head -3
        echo
    else
        echo "(no dice binary at $dice: labels not summarised)"
    fi
    "$py" "$here/check_truth_fit.py" "$dest/euroc-mh01"
    "$py" "$here/check_truth_fit.py" "$dest/kitti00-seq"
} | tee "$here/results/vo-summary.txt"
# The EuRoC folder for 6-DoF models (--full-motion): the same files, hard-linked, without
# the odometry's planar cramer-rao.csv and robust-shift.csv (dice trains a 6-DoF model
# beside no 3x3 bound).
six=$dest/euroc-mh01-6dof
rm -rf "$six" && mkdir -p "$six/cam0"
for f in rgb.txt groundtruth.txt estimate.txt calib.json; do ln -f "$dest/euroc-mh01/$f" "$six/$f"; done
for f in "$dest/euroc-mh01/cam0/"*.png; do ln -f "$f" "$six/cam0/"; done
