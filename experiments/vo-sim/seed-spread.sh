#!/usr/bin/env bash
# Does the test-loop result hold for another training seed? Trains configs/vo.json and
# configs/vo-rest.json (the headline's run, trained on e − δ) again with each SEED on the
# training set experiments/vo-sim/reproduce-paper.sh made (nothing else changes: data, config,
# epochs), scores each run on the same test loops
# and on each final draw of WORKDIR (experiments/vo-sim/draw-final-loops.sh's) with
# experiments/vo-sim/score-loops.sh, copying the loops' data from seed 0's scoring of them, and writes
# experiments/vo-sim/results/seed-spread.md: per training seed, method (tuning_table.HEADLINE_HISTORY: dice,
# dice+cramer-rao and each headline since) and scenario, on the test loops and on each final draw, the
# loops that fail the fresh-loop bar (the method's mean LL below the constant's, or its
# loop-closed APE above 1.25 times the constant's), the mean APE ratio and the smallest
# LL margin.
# Seed 0 is reproduce-paper's own run. No choice is made on these loops; the seeds are
# fixed by whoever runs it, not chosen on a result. With no SEED it scores the seeds
# already trained on the loops they lack, and rewrites the report.
# Usage: experiments/vo-sim/seed-spread.sh [WORKDIR] SEED...   (WORKDIR: reproduce-paper's, default runs/paper)
set -euo pipefail
cd "$(dirname "$0")/../.."
source experiments/vo-sim/training-sets.sh
work=runs/paper
if [[ -d "${1:-}" ]]; then work=$1; shift; fi
[[ -f "$work/train/labels.csv" && -d "$work/test" ]] || { echo "run experiments/vo-sim/reproduce-paper.sh first ($work)" >&2; exit 1; }
cargo build --release -q --workspace  # target/release/dice, as the README's Install builds it
dice=target/release/dice
for seed in "$@"; do
    rm -rf "$work/seed-$seed"
    "$dice" train --config configs/vo.json --data "$work/train" --out "$work/seed-$seed/run" --seed "$seed"
    "$dice" train --config configs/vo-rest.json --data "$work/train" --out "$work/seed-$seed/run-rest" --seed "$seed"
done
# The test loops and every final draw under WORKDIR (experiments/vo-sim/draw-final-loops.sh's), for each
# other training seed's run not yet scored on all of a group's loops with the headline
# (a report from before the headline's method was scored counts as missing).
headline=$(python3 -c 'import sys; sys.path.insert(0, "scripts"); from tuning_table import HEADLINE; print(HEADLINE)')
for run in "$work"/seed-[0-9]*/run; do
    trained "$run" || continue
    for group in "$work/test" "$work"/final*; do
        [[ -d "$group" ]] || continue
        out=${run%/run}/${group##*/}
        # The headline is the rest run's; a seed without one is scored up to the e run's last.
        rest=() want=dice+cramer-rao+shift
        if trained "${run%/run}/run-rest"; then rest=(--rest "${run%/run}/run-rest") want=$headline; fi
        [[ $(grep -rlF --include=trajectory.json "\"$want\"" "$out" 2>/dev/null | wc -l) != $(loop_specs "$group" | wc -l) ]] || continue
        # shellcheck disable=SC2046 # the loop list is words
        bash experiments/vo-sim/score-loops.sh --data-from "$group" "${rest[@]}" "$run" "$out" "$(loop_length "$group")" $(loop_specs "$group")
    done
done
python3 - "$work" <<'PY'
import sys
from pathlib import Path
sys.path.insert(0, "scripts")
from tuning_table import SCENARIOS as scenarios, HEADLINE_HISTORY, bar_cells, loops
work = Path(sys.argv[1])
seeds = [("0", work)] + sorted(((d.name[5:], d) for d in work.glob("seed-[0-9]*") if (d / "test").is_dir()),
                               key=lambda r: int(r[0]))
lines = ["# The test loops under other training seeds", "",
         "Produced by `experiments/vo-sim/seed-spread.sh`: configs/vo.json and configs/vo-rest.json (the headline's networks, on",
         "e − δ) trained again on reproduce-paper's training set with each seed (seed 0: the tables' run and",
         "run-rest), scored on the same test loops and on each final draw",
         "(`experiments/vo-sim/draw-final-loops.sh`'s; this script scores the other seeds' runs on them). Per method and scenario:",
         "the loops failing the bar (the method's mean LL below the constant's, or its APE above 1.25 times",
         "the constant's), the mean APE ratio to the constant, and the smallest margin of the method's mean",
         "LL over the constant's.", "",
         "| training seed | loops | method | " + " | ".join(scenarios) + " |", "|---" * (len(scenarios) + 3) + "|"]
for seed, d in seeds:
    for group in [d / "test", *sorted(d.glob("final*"))]:
        for method in HEADLINE_HISTORY:
            if not all(method in e for v in loops(group).values() for e, _ in v):
                lines.append(f"| {seed} | {group.name} | {method} | " + " | ".join(["not scored (no run-rest)"] * len(scenarios)) + " |")
                continue
            lines.append(f"| {seed} | {group.name} | {method} | " + " | ".join(bar_cells(group, method)) + " |")
Path("experiments/vo-sim/results/seed-spread.md").write_text("\n".join(lines) + "\n")
print("\n".join(lines))
PY
