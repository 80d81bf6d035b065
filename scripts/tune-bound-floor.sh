#!/usr/bin/env bash
# Two other ways to put the scaled Cramér–Rao bound under dice's covariance, beside the
# headline's ½(R + c·B): the bound as a floor, max(R, c·B) in the Loewner order, and the
# mixture with a quarter of the weight, ¾R + ¼c·B (scripts/score-bound-floor.py). Scored
# on the 48 headline tuning loops (scripts/tune-headline.sh's, which must have run) with
# the tables' run and each SEED's (WORKDIR/seed-SEED/run), into WORKDIR/bound-floor/seed-N;
# writes results/tuning-bound-floor.md, the odds of a final draw for each
# (scripts/draw-odds.py, over the 36 loops on unseen floors), and
# results/tuning-bound-floor-margins.md, their LL margins over all 48 loops
# (scripts/tuning_table.py). Those loops chose the
# headline, so this is a look, not a choice: either would have to pass a rule on fresh
# tuning loops before it could replace the mixture.
# Usage: scripts/tune-bound-floor.sh [WORKDIR] SEED...   (WORKDIR: reproduce-paper's, default runs/paper)
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/training-sets.sh
work=runs/paper
if [[ -d "${1:-}" ]]; then work=$1; shift; fi
cargo build --release -q --workspace  # target/release/dice, as the README's Install builds it
python=$(numpy_python)
rows=()
for seed in 0 "$@"; do
    run=$work/seed-$seed/run
    [[ $seed == 0 ]] && run=$work/run
    scored=$work/headline/seed-$seed out=$work/bound-floor/seed-$seed
    [[ -d "$scored" ]] || { echo "no $scored: run scripts/tune-headline.sh first" >&2; exit 1; }
    [[ $(find "$out" -name trajectory.json 2>/dev/null | wc -l) == $(find "$scored" -mindepth 2 -maxdepth 2 -name trajectory.json | wc -l) ]] ||
        "$python" scripts/score-bound-floor.py "$run" "$scored" "$out"
    rows+=("dice+cramer-rao, ½R + ½c·B, training seed $seed=$out@dice+cramer-rao"
           "floor, max(R, c·B), training seed $seed=$out@file:floor.csv"
           "quarter, ¾R + ¼c·B, training seed $seed=$out@file:quarter.csv")
done
python3 scripts/draw-odds.py results/tuning-bound-floor.md \
    "The bound as a floor or a quarter member, on the headline tuning loops" "${rows[@]}" > /dev/null
python3 scripts/tuning_table.py results/tuning-bound-floor-margins.md \
    "The bound as a floor or a quarter member: margins over the constant on the headline tuning loops" "${rows[@]}" > /dev/null
