#!/usr/bin/env bash
# A soft variance ceiling (sizes above training's range compressed by log or sqrt, not
# clipped; scripts/score-variance-compression.py, whose doc states the rule it is judged
# by) on three sets of tuning loops already scored by scripts/score-loops.sh: training
# seed 0's 22 (WORKDIR/tuning, run WORKDIR/run), its 24 fresh ones (FRESH, seeds 401-424,
# from scripts/tune-ceiling-fresh.sh, same run) and training seed 2's 22
# (WORKDIR/seed-2/tuning, run WORKDIR/seed-2/run); writes results/tuning-variance-compression.md.
# Usage: scripts/tune-variance-compression.sh WORKDIR FRESH
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/training-sets.sh
work=$1 fresh=$2
cargo build --release -q --workspace  # target/release/dice, as the README's Install builds it
python=$(numpy_python)
rows=()
for set in "seed 0=$work/run=$work/tuning=$work/compression" \
           "seed 0, fresh loops 401-424=$work/run=$fresh=$work/compression-fresh" \
           "seed 2=$work/seed-2/run=$work/seed-2/tuning=$work/seed-2/compression"; do
    IFS== read -r name run scored out <<<"$set"
    "$python" scripts/score-variance-compression.py "$run" "$work/train" "$scored" "$out"
    rows+=("$name: dice=$scored"
        "$name: dice, variances above the ceiling log-compressed=$out@file:log.csv"
        "$name: dice, variances above the ceiling sqrt-compressed=$out@file:sqrt.csv"
        "$name: dice+cramer-rao=$scored@dice+cramer-rao"
        "$name: the same, log-compressed=$out@file:log-mixture.csv"
        "$name: the same, sqrt-compressed=$out@file:sqrt-mixture.csv")
done
python3 scripts/tuning_table.py results/tuning-variance-compression.md \
    "A soft variance ceiling: sizes above the training range compressed, not clipped" "${rows[@]}"
