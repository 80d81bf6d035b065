#!/usr/bin/env bash
# The scaled Cramér–Rao bound as one more ensemble member (`dice+cramer-rao`), measured
# on the tuning loops only, for reproduce-paper's run (training seed 0) and for
# configs/vo.json trained again with each SEED: trains it where WORKDIR/seed-SEED/run is
# absent, scores its tuning loops (scripts/score-loops.sh, which scores the mixture beside
# the ensemble alone) where they are absent or were scored without the mixture, scores on
# them the bound with one factor per component, alone and mixed in
# (scripts/score-bound-factors.py), and dice with its variances capped at the training
# set's largest squared errors, alone and mixed in (scripts/score-variance-ceiling.py),
# each script's doc stating the rule it is judged by, and writes
# results/tuning-bound-mixture.md.
#
# The rule, written before any loop was scored (c0e4a17): the mixture is adopted (as a
# product mode that reads the bound at predict time) only if it fails the per-loop bar
# (mean LL below the constant's, or loop-closed APE above 1.25 times the constant's) on
# fewer of the 22 tuning loops than the ensemble alone, scored on the same run; on a tie
# it is not.
# Usage: scripts/tune-bound-mixture.sh [WORKDIR] SEED...   (WORKDIR: reproduce-paper's, default runs/paper)
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/training-sets.sh
work=runs/paper
if [[ -d "${1:-}" ]]; then work=$1; shift; fi
[[ -f "$work/train/labels.csv" && -d "$work/tuning" ]] || { echo "run scripts/reproduce-paper.sh first ($work)" >&2; exit 1; }
cargo build --release -q --workspace  # target/release/dice, as the README's Install builds it
python=$(numpy_python)
dice=target/release/dice
rows=()
for seed in 0 "$@"; do
    dir=$work/seed-$seed
    [[ $seed == 0 ]] && dir=$work
    if ! trained "$dir/run"; then
        "$dice" train --config configs/vo.json --data "$work/train" --out "$dir/run" --seed "$seed"
    fi
    if [[ ! -d "$dir/tuning" || -n "$(grep -L '"dice+cramer-rao"' "$dir"/tuning/*/eval.json)" ]]; then
        # shellcheck disable=SC2086
        bash scripts/score-loops.sh "$dir/run" "$dir/tuning" "$loop_frames" $tuning_loops
    fi
    for lever in bound-factors:factors variance-ceiling:ceiling; do
        "$python" "scripts/score-${lever%:*}.py" "$dir/run" "$work/train" "$dir/tuning" "$dir/${lever#*:}"
    done
    rows+=("\`configs/vo.json\`, training seed $seed=$dir/tuning"
        "the same with the scaled bound as one more member, ½(R + c·σ̂²(JᵀJ)⁻¹)=$dir/tuning@dice+cramer-rao"
        "the same with one factor per component, ½(R + S^½σ̂²(JᵀJ)⁻¹S^½)=$dir/factors@file:mixture.csv"
        "the bound alone with one factor per component, S^½σ̂²(JᵀJ)⁻¹S^½=$dir/factors@file:bound.csv"
        "dice with the variance ceiling, DRD=$dir/ceiling@file:ceiling.csv"
        "the same with the scaled bound as one more member, ½(DRD + c·σ̂²(JᵀJ)⁻¹)=$dir/ceiling@file:mixture.csv")
done
python3 scripts/tuning_table.py results/tuning-bound-mixture.md \
    "dice's covariances after training: the scaled Cramér–Rao bound as one more member, one factor per component, a variance ceiling" "${rows[@]}"
