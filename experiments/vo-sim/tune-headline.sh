#!/usr/bin/env bash
# Which covariance the tables lead with: dice's ensemble alone, or `dice+cramer-rao` (the
# odometry's Cramér–Rao bound, scaled by the factor fitted at training, as one more
# member, ½(R + c·B); `dice predict --method dice+cramer-rao`). Decided on 48 fresh tuning loops that
# no earlier choice looked at (16 per scenario: 4 on the training floor 7, 12 each on a
# floor 1001-1036 of its own, which no training set, no other loop and no final draw,
# floors 100-999, shows), scored with configs/vo.json trained with seed 0
# (reproduce-paper's run) and with each SEED (WORKDIR/seed-SEED/run, trained here where
# absent), into WORKDIR/headline/seed-SEED; writes experiments/vo-sim/results/tuning-headline.md, and
# experiments/vo-sim/results/draw-odds.md (experiments/vo-sim/draw-odds.py).
#
# The rule, written before any of these loops was scored: for each method and training
# seed, count the places it misses the fresh-loop bar on these loops: each loop where its
# mean LL is below the constant's or its loop-closed APE above 1.25 times the
# constant's, and each scenario where its mean APE ratio to the constant is 1 or more.
# dice+cramer-rao becomes the headline (the bar is judged on it, the tables and the
# README lead with it) only if, summed over the training seeds, it misses in fewer places
# than dice alone, and for no single training seed in more; otherwise dice alone stays.
# The decision is made with training seeds 0, 1 and 2 (`experiments/vo-sim/tune-headline.sh
# runs/paper 1 2`; seed-spread.sh's seeds).
# Usage: experiments/vo-sim/tune-headline.sh [WORKDIR] SEED...   (WORKDIR: reproduce-paper's, default runs/paper)
set -euo pipefail
cd "$(dirname "$0")/../.."
source experiments/vo-sim/training-sets.sh
work=runs/paper
if [[ -d "${1:-}" ]]; then work=$1; shift; fi
[[ -f "$work/train/labels.csv" ]] && trained "$work/run" || { echo "run experiments/vo-sim/reproduce-paper.sh first ($work)" >&2; exit 1; }
cargo build --release -q --workspace  # target/release/dice, as the README's Install builds it
dice=target/release/dice
loops=()
seed=600 floor=1000
for scenario in dynamic white-wall unseen-dynamic; do
    for i in $(seq 16); do
        seed=$((seed + 1))
        if ((i <= 4)); then loops+=("$scenario:$seed:7"); else floor=$((floor + 1)); loops+=("$scenario:$seed:$floor"); fi
    done
done
dirs=()
for seed in 0 "$@"; do
    run=$(seed_run "$work" "$seed")
    trained "$run" || "$dice" train --config configs/vo.json --data "$work/train" --out "$run" --seed "$seed"
    out=$work/headline/seed-$seed
    score_loops_once "$run" "$out" "${loops[@]}"
    dirs+=("$out")
done
rows=()
for d in "${dirs[@]}"; do
    rows+=("dice, training seed ${d##*seed-}=$d" "dice+cramer-rao, training seed ${d##*seed-}=$d@dice+cramer-rao")
done
python3 experiments/vo-sim/tuning_table.py experiments/vo-sim/results/tuning-headline.md \
    "The headline method on 48 fresh tuning loops: dice alone or dice+cramer-rao" "${rows[@]}" > /dev/null
python3 - experiments/vo-sim/results/tuning-headline.md "${dirs[@]}" <<'PY'
import sys
from pathlib import Path
sys.path.insert(0, "scripts")
from tuning_table import places_missed

out, dirs = Path(sys.argv[1]), sys.argv[2:]
lines = ["", "Places each method misses the bar (failing loops plus scenarios whose mean APE ratio is 1 or more):", "",
         "| training seed | dice | dice+cramer-rao |", "|---|---|---|"]
total = {"dice": 0, "dice+cramer-rao": 0}
worse_somewhere = False
for d in dirs:
    n = {m: places_missed(d, m) for m in total}
    lines.append(f"| {d.rsplit('seed-', 1)[1]} | {n['dice']} | {n['dice+cramer-rao']} |")
    total = {m: total[m] + n[m] for m in total}
    worse_somewhere |= n["dice+cramer-rao"] > n["dice"]
lines.append(f"| all | {total['dice']} | {total['dice+cramer-rao']} |")
adopted = total["dice+cramer-rao"] < total["dice"] and not worse_somewhere
lines += ["", "By the rule (experiments/vo-sim/tune-headline.sh): " + ("dice+cramer-rao becomes the headline method." if adopted
          else "dice alone stays the headline method.")]
out.write_text(out.read_text() + "\n".join(lines) + "\n")
print(out.read_text())
PY
# How often a final draw would pass, per method, on the loops here that lie on unseen floors
# (a measurement, after the rule: it chooses nothing).
python3 experiments/vo-sim/draw-odds.py experiments/vo-sim/results/draw-odds.md "The odds of a final draw, per method" "${dirs[@]}" > /dev/null
