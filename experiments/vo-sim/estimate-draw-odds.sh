#!/usr/bin/env bash
# The odds of a final draw on loops that chose nothing. experiments/vo-sim/results/draw-odds.md measures them
# on the headline tuning loops, which chose the headline method, so the headline's odds
# there lean its way. This draws 36 loops no choice has looked at (seeds 701-736, 12 per
# scenario, each on a floor 1101-1136 of its own: no training set, tuning loop, headline
# loop or final draw shows them), scores on them the tables' run and each SEED's
# (WORKDIR/seed-SEED/run, which experiments/vo-sim/seed-spread.sh trains), into WORKDIR/odds/seed-N,
# and writes experiments/vo-sim/results/draw-odds-fresh.md (experiments/vo-sim/draw-odds.py). It chooses nothing: no
# config, method or rule may be judged on these loops, which are looked at once done.
# Usage: experiments/vo-sim/estimate-draw-odds.sh [WORKDIR] SEED...   (WORKDIR: reproduce-paper's, default runs/paper)
set -euo pipefail
cd "$(dirname "$0")/../.."
source experiments/vo-sim/training-sets.sh
work=runs/paper
if [[ -d "${1:-}" ]]; then work=$1; shift; fi
trained "$work/run" || { echo "run experiments/vo-sim/reproduce-paper.sh first ($work)" >&2; exit 1; }
cargo build --release -q --workspace  # target/release/dice, as the README's Install builds it
mapfile -t loops < <(fresh_loops 700 1100)
dirs=()
for s in 0 "$@"; do
    run=$(seed_run "$work" "$s")
    trained "$run" || { echo "no $run: run experiments/vo-sim/seed-spread.sh $s" >&2; exit 1; }
    out=$work/odds/seed-$s
    score_loops_once "$run" "$out" "${loops[@]}"
    dirs+=("$out")
done
python3 experiments/vo-sim/draw-odds.py experiments/vo-sim/results/draw-odds-fresh.md \
    "The odds of a final draw, per method, on 36 loops that chose nothing" "${dirs[@]}" > /dev/null
