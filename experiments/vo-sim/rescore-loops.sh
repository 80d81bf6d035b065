#!/usr/bin/env bash
# Scores WORKDIR/run (and WORKDIR/run-rest, the run trained on e − δ, where there is one)
# again on every group of loops reproduce-paper scored (WORKDIR/tuning, WORKDIR/test and
# each final draw WORKDIR/final*), copying each loop's simulated data
# instead of simulating it again (experiments/vo-sim/score-loops.sh --data-from): for a method added
# to score-loops.sh after the run was trained, without training it again. A final draw's
# drawn.txt is kept; Fig. 7 is drawn again (experiments/vo-sim/draw-fig7.sh) where there is a rest
# run. Then refresh the tables with experiments/vo-sim/paper_tables.py and the other
# training seeds with experiments/vo-sim/seed-spread.sh (after removing their scored groups).
# Usage: experiments/vo-sim/rescore-loops.sh [WORKDIR]   (WORKDIR: reproduce-paper's, default runs/paper)
set -euo pipefail
cd "$(dirname "$0")/../.."
source experiments/vo-sim/training-sets.sh
work=${1:-runs/paper}
trained "$work/run" && [[ -d "$work/test" ]] || { echo "run experiments/vo-sim/reproduce-paper.sh first ($work)" >&2; exit 1; }
cargo build --release -q --workspace  # target/release/dice, as the README's Install builds it
rest=()
if trained "$work/run-rest"; then rest=(--rest "$work/run-rest"); fi
for group in "$work/tuning" "$work/test" "$work"/final*; do
    [[ -d "$group" && $group != *.scored-before ]] || continue
    aside=$group.scored-before
    [[ -e "$aside" ]] || mv "$group" "$aside"  # a stopped rescore left it aside: start from it again
    mkdir -p "$group"
    if [[ -f "$aside/drawn.txt" ]]; then cp "$aside/drawn.txt" "$group/"; fi
    # shellcheck disable=SC2046 # the loop list is words
    bash experiments/vo-sim/score-loops.sh --data-from "$aside" "${rest[@]}" "$work/run" "$group" "$(loop_length "$aside")" $(loop_specs "$aside")
    rm -rf "$aside"
done
if (( ${#rest[@]} )); then bash experiments/vo-sim/draw-fig7.sh "$work"; fi
