#!/usr/bin/env bash
# Speed of dice against the same network in JAX, measured in one run on this
# machine (crates/dice-train/benches/speed.rs and scripts/bench_jax.py, the
# paper's Sec. V-C network on 48x64 frames, p = 3): training samples/s at
# mini-batch 500, inference frames/s at batch 1 and 256 (and what the familiarity
# guard's search adds to the latter), and end-to-end
# `dice predict` frames/s on 640x480 PNG files against decoding them alone, with
# the peak memory of that predict. Makes a venv with JAX (CPU, from PyPI) in
# WORKDIR the first time. Writes experiments/speed/results/bench.txt.
# Usage: scripts/bench.sh [WORKDIR]   (default: runs/bench)
set -euo pipefail
cd "$(dirname "$0")/.."
work=${1:-runs/bench}
venv=$work/jax-venv
mkdir -p "$work" experiments/speed/results
cargo build --release -q --workspace  # target/release/dice, as the README's Install builds it
if [[ ! -x $venv/bin/python ]]; then
    python3 -m venv "$venv"
    "$venv/bin/pip" install -q "jax[cpu]" numpy pillow
fi
rm -rf "$work/frames" "$work/run"
# 512 frames of 640x480 greyscale texture, and a labels.csv of random errors.
"$venv/bin/python" - "$work/frames" 512 <<'PY'
import os, sys
import numpy as np
from PIL import Image
out, n = sys.argv[1], int(sys.argv[2])
os.makedirs(out)
rng = np.random.default_rng(0)
base = rng.uniform(0, 255, (120, 160))
rows = ["frame,e0,e1,e2"]
for i in range(n):
    img = np.kron(np.roll(base, i, axis=1), np.ones((4, 4))) + rng.normal(0, 8, (480, 640))
    Image.fromarray(np.clip(img, 0, 255).astype(np.uint8)).save(f"{out}/{i:05d}.png")
    rows.append(f"{i:05d}.png," + ",".join(f"{v:.6e}" for v in rng.normal(0, 1, 3)))
open(f"{out}/labels.csv", "w").write("\n".join(rows) + "\n")
PY
DICE_BENCH_FRAMES=$(realpath "$work/frames") cargo bench -q --workspace --bench speed > "$work/dice.txt"
"$venv/bin/python" scripts/bench_jax.py > "$work/jax.txt"
dice=target/release/dice
"$dice" train --config configs/paper.json --data "$work/frames" --out "$work/run" --epochs 1 2> /dev/null > /dev/null
for i in 1 2 3; do
    /usr/bin/time -f "%e %M" -o "$work/predict-$i.txt" "$dice" predict --model "$work/run" "$work/frames" -o "$work/covs.csv" 2> /dev/null
done
python3 - "$work" <<'PY' | tee experiments/speed/results/bench.txt
import sys, os, statistics
work = sys.argv[1]
read = lambda f: dict((k, float(v)) for k, v in (l.split() for l in open(f"{work}/{f}") if l.strip()))
dice, jax = read("dice.txt"), read("jax.txt")
runs = [open(f"{work}/predict-{i}.txt").read().split() for i in (1, 2, 3)]
seconds = statistics.median(float(r[0]) for r in runs)
rss_mib = max(int(r[1]) for r in runs) / 1024
frames = sum(1 for f in os.listdir(f"{work}/frames") if f.endswith(".png"))
cpu = next(l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name"))
print(f"machine: {os.cpu_count()} cores, {cpu}")
print(f"{'':34} {'dice':>10} {'JAX':>10} {'dice/JAX':>9}")
for key, name in [("train_samples_per_s", "training, mini-batch 500 (samples/s)"),
                  ("infer_batch256_frames_per_s", "inference, batch 256 (frames/s)"),
                  ("infer_batch1_frames_per_s", "inference, batch 1 (frames/s)")]:
    print(f"{name:34} {dice[key]:>10.1f} {jax[key]:>10.1f} {dice[key] / jax[key]:>9.2f}")
print(f"  (inference is dice's own forward pass, FastNet; through Burn's: {dice['infer_burn_batch256_frames_per_s']:.1f} at batch 256, {dice['infer_burn_batch1_frames_per_s']:.1f} at batch 1)")
g = dice["guard_batch256_frames_per_s"]
n = dice["infer_batch256_frames_per_s"]
print(f"familiarity guard, batch 256 (frames/s): {g:.1f} alone; network and guard together {1 / (1 / n + 1 / g):.1f}, {(1 / (1 / n + 1 / g)) / n:.2f} of the network alone")
e2e = frames / seconds
print(f"dice predict on {frames} 640x480 PNGs: {e2e:.1f} frames/s (median of 3, model loading included),")
one, every = dice['decode_png_frames_per_s'], dice['decode_png_parallel_frames_per_s']
print(f"  {e2e / one:.2f} of decoding them alone on one thread ({one:.1f} frames/s), {e2e / every:.2f} of decoding them on every core ({every:.1f} frames/s); peak RSS {rss_mib:.0f} MiB")
PY
