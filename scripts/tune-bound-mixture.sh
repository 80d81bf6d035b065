#!/usr/bin/env bash
# The scaled Cramér–Rao bound as one more ensemble member (`dice+cramer-rao`), measured
# on the tuning loops only, for reproduce-paper's run (training seed 0) and for
# configs/vo.json trained again with each SEED: trains it where WORKDIR/seed-SEED/run is
# absent, scores its tuning loops (scripts/score-loops.sh) where they are, then scores
# the mixture on each run's loops (scripts/score-bound-mixture.py, whose doc states the
# rule it was judged by) and writes results/tuning-bound-mixture.md.
# Usage: scripts/tune-bound-mixture.sh [WORKDIR] SEED...   (WORKDIR: reproduce-paper's, default runs/paper)
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/training-sets.sh
work=runs/paper
if [[ -d "${1:-}" ]]; then work=$1; shift; fi
[[ -f "$work/train/labels.csv" && -d "$work/tuning" ]] || { echo "run scripts/reproduce-paper.sh first ($work)" >&2; exit 1; }
cargo build --release -q --workspace  # target/release/dice, as the README's Install builds it
dice=target/release/dice
rows=()
for seed in 0 "$@"; do
    dir=$work/seed-$seed
    [[ $seed == 0 ]] && dir=$work
    if [[ ! -f "$dir/run/manifest.json" ]]; then
        "$dice" train --config configs/vo.json --data "$work/train" --out "$dir/run" --seed "$seed"
    fi
    if [[ ! -d "$dir/tuning" ]]; then
        # shellcheck disable=SC2086
        bash scripts/score-loops.sh "$dir/run" "$dir/tuning" "$loop_frames" $tuning_loops
    fi
    python3 scripts/score-bound-mixture.py "$dir/run" "$dir/tuning" "$dir/mixture"
    rows+=("\`configs/vo.json\`, training seed $seed=$dir/tuning"
        "the same with the scaled bound as one more member, ½(R + c·σ̂²(JᵀJ)⁻¹)=$dir/mixture")
done
python3 scripts/tuning_table.py results/tuning-bound-mixture.md \
    "The scaled Cramér–Rao bound as one more ensemble member" "${rows[@]}"
