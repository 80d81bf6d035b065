#!/usr/bin/env bash
# Training and prediction on a GPU (--backend wgpu) against flex on the CPU, in one
# run on one machine: the paper's Sec. V-C network (configs/paper.json) trained for
# EPOCHS epochs on N simulated visual-odometry frames, then `dice predict` on them,
# each timed on both backends. Writes experiments/speed/results/bench-gpu.txt with the device wgpu
# used and the ratios. On lavapipe (no GPU) it runs, and its figures mean nothing.
# Usage: experiments/speed/bench-gpu.sh [N] [EPOCHS]   (default 4000 frames, 3 epochs)
set -euo pipefail
cd "$(dirname "$0")/../.."
n=${1:-4000} epochs=${2:-3}
cargo build --release -q --workspace --features dice-cli/wgpu
dice=${CARGO_TARGET_DIR:-target}/release/dice
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
"$dice" simulate vo --out "$work/data" --scenario dynamic --n "$n" --seed 41 > /dev/null
python3 - "$work/paper.json" "$epochs" <<'PY'
import json, sys
cfg = json.load(open("configs/paper.json"))
cfg.update(epochs=int(sys.argv[2]), patience=None)
json.dump(cfg, open(sys.argv[1], "w"))
PY
seconds() { local t0; t0=$(date +%s.%N); "$@" > /dev/null 2>&1; python3 -c "import sys; print(f'{float(sys.argv[2]) - float(sys.argv[1]):.2f}')" "$t0" "$(date +%s.%N)"; }
declare -A train predict
for backend in flex wgpu; do
    train[$backend]=$(seconds "$dice" train --backend "$backend" --config "$work/paper.json" --data "$work/data" --out "$work/run-$backend")
    # Warm (the first call also compiles wgpu's kernels), then timed.
    seconds "$dice" predict --backend "$backend" --model "$work/run-$backend" "$work/data" > /dev/null
    predict[$backend]=$(seconds "$dice" predict --backend "$backend" --model "$work/run-$backend" "$work/data")
done
adapter=$(command -v nvidia-smi > /dev/null && nvidia-smi --query-gpu=name --format=csv,noheader | head -1 || true)
[[ -n $adapter ]] || adapter=$(command -v vulkaninfo > /dev/null && vulkaninfo --summary 2>/dev/null | awk -F'= ' '/deviceName/ {print $2; exit}' || echo unknown)
{
    echo "machine: $(nproc) cores, $(awk -F': ' '/model name/ {print $2; exit}' /proc/cpuinfo); wgpu device: $adapter"
    echo "configs/paper.json, $epochs epochs on $n simulated frames (seconds, whole processes)"
    printf '%-34s %10s %10s %12s\n' "" flex wgpu "flex/wgpu"
    for what in train predict; do
        declare -n t=$what
        printf '%-34s %10s %10s %12s\n' "$what" "${t[flex]}" "${t[wgpu]}" "$(python3 -c "import sys; print(f'{float(sys.argv[1]) / float(sys.argv[2]):.2f}')" "${t[flex]}" "${t[wgpu]}")"
    done
} | tee experiments/speed/results/bench-gpu.txt
