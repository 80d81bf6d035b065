#!/usr/bin/env bash
# Peak memory of `dice labels` on ROS 2 bags (MCAP) of 1,000 and 10,000 frames of a
# 160×120 mono8 camera with PoseStamped truth and estimate, written by the rosbags
# Python library (in a venv of its own): a bag is streamed, so the peak should not
# grow with the bag. Peak RSS from GNU time. Writes experiments/speed/results/bag-memory.txt.
# Usage: experiments/speed/bench-bag.sh [WORKDIR]   (default: runs/bench-bag; needs about 250 MB of disk)
set -euo pipefail
cd "$(dirname "$0")/../.."
work=${1:-runs/bench-bag}
venv=${VENV:-target/bag-fixture-venv}
[[ -x "$venv/bin/python" ]] || python3 -m venv "$venv"
"$venv/bin/pip" install -q 'rosbags==0.11.9' 'numpy>=1.26'
cargo build --release -q --workspace  # target/release/dice, as the README's Install builds it
dice=$(realpath target/release/dice)
rm -rf "$work"
mkdir -p "$work" experiments/speed/results
for n in 1000 10000; do
    "$venv/bin/python" - "$work/bag$n" "$n" <<'PY'
import sys
import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
path, n = sys.argv[1], int(sys.argv[2])
ts = get_typestore(Stores.ROS2_HUMBLE)
T = ts.types
rng = np.random.default_rng(1)
texture = (rng.random((120, 400)) * 255).astype(np.uint8)
def header(k):
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=1000 + k // 10, nanosec=(k % 10) * 100_000_000), frame_id="map")
def pose(k, noise):
    p = T["geometry_msgs/msg/Point"](x=0.01 * k + noise, y=0.0, z=0.0)
    q = T["geometry_msgs/msg/Quaternion"](x=-0.5, y=0.5, z=-0.5, w=0.5)  # a forward optical camera
    return T["geometry_msgs/msg/PoseStamped"](header=header(k), pose=T["geometry_msgs/msg/Pose"](position=p, orientation=q))
with Writer(path, version=8, storage_plugin=StoragePlugin.MCAP) as w:
    cam = w.add_connection("/camera", "sensor_msgs/msg/Image", typestore=ts)
    gt = w.add_connection("/truth", "geometry_msgs/msg/PoseStamped", typestore=ts)
    est = w.add_connection("/estimate", "geometry_msgs/msg/PoseStamped", typestore=ts)
    for k in range(n):
        t = (1000 + k // 10) * 10**9 + (k % 10) * 100_000_000
        s = k % 240
        img = T["sensor_msgs/msg/Image"](header=header(k), height=120, width=160, encoding="mono8", is_bigendian=0,
                                         step=160, data=np.ascontiguousarray(texture[:, s:s + 160]).reshape(-1))
        w.write(cam, t, ts.serialize_cdr(img, "sensor_msgs/msg/Image"))
        w.write(gt, t, ts.serialize_cdr(pose(k, 0.0), "geometry_msgs/msg/PoseStamped"))
        w.write(est, t, ts.serialize_cdr(pose(k, 1e-4 * rng.normal()), "geometry_msgs/msg/PoseStamped"))
PY
done
peak() { /usr/bin/time -f "%M %e" -o "$work/time.txt" "$@" > /dev/null 2>&1; cat "$work/time.txt"; }
{
    echo "machine: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //')"
    echo "dice labels on a ROS 2 bag (MCAP, 160x120 mono8 + two PoseStamped topics): frames, bag size, peak RSS, seconds"
    for n in 1000 10000; do
        size=$(du -sm "$work/bag$n" | cut -f1)
        read -r kib secs < <(peak "$dice" labels --data "$work/bag$n" --image-topic /camera --groundtruth-topic /truth \
            --estimate-topic /estimate -o "$work/set$n/labels.csv")
        awk -v n=$n -v s="$size" -v k="$kib" -v t="$secs" 'BEGIN { printf "  %6d frames  %5d MiB  %5.0f MiB  %6.1f s\n", n, s, k / 1024, t }'
    done
} | tee experiments/speed/results/bag-memory.txt
