#!/usr/bin/env bash
# Does the test-loop result hold for another training seed? Trains configs/vo.json
# again with each SEED on the training set scripts/reproduce-paper.sh made (nothing
# else changes: data, config, epochs), scores each run on the same test loops
# (scripts/score-loops.sh) and writes results/seed-spread.md: per training seed and
# scenario, the loops that fail the fresh-loop bar (dice's mean LL below the
# constant's, or its loop-closed APE above 1.25 times the constant's), the mean APE
# ratio and the smallest LL margin. Seed 0 is reproduce-paper's own run. No choice is
# made on these loops; the seeds are fixed by whoever runs it, not chosen on a result.
# Usage: scripts/seed-spread.sh [WORKDIR] SEED...   (WORKDIR: reproduce-paper's, default runs/paper)
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/training-sets.sh
work=runs/paper
if [[ -d "${1:-}" ]]; then work=$1; shift; fi
[[ -f "$work/train/labels.csv" && -d "$work/test" ]] || { echo "run scripts/reproduce-paper.sh first ($work)" >&2; exit 1; }
cargo build --release -q --workspace  # target/release/dice, as the README's Install builds it
dice=target/release/dice
n_test=$(loop_length "$work/test")
specs=$(loop_specs "$work/test")
for seed in "$@"; do
    rm -rf "$work/seed-$seed"
    "$dice" train --config configs/vo.json --data "$work/train" --out "$work/seed-$seed/run" --seed "$seed"
    # shellcheck disable=SC2086
    bash scripts/score-loops.sh "$work/seed-$seed/run" "$work/seed-$seed/test" "$n_test" $specs
done
python3 - "$work" <<'PY'
import json, sys
from pathlib import Path
work = Path(sys.argv[1])
runs = [("0", work / "test")] + sorted(((d.name[5:], d / "test") for d in work.glob("seed-[0-9]*") if (d / "test").is_dir()),
                                       key=lambda r: int(r[0]))
scenarios = ["dynamic", "white-wall", "unseen-dynamic"]
lines = ["# The test loops under other training seeds", "",
         f"Produced by `scripts/seed-spread.sh`: configs/vo.json trained again on reproduce-paper's training set with",
         "each seed (seed 0: the tables' run), scored on the same test loops. Per scenario: the loops failing the",
         "bar (dice's mean LL below the constant's, or its APE above 1.25 times the constant's), the mean APE",
         "ratio dice/constant, and the smallest margin of dice's mean LL over the constant's.", "",
         "| training seed | " + " | ".join(scenarios) + " |", "|---" * (len(scenarios) + 1) + "|"]
for seed, d in runs:
    cells = []
    for s in scenarios:
        rows = []
        for loop in sorted(d.glob(f"{s}-[0-9]*-[0-9]*")):
            ev = {m["method"]: m for m in json.load(open(loop / "eval.json"))["methods"]}
            tr = {m["method"]: m for m in json.load(open(loop / "trajectory.json"))["methods"]}
            rows.append((ev["dice"]["ll"] - ev["constant"]["ll"], tr["dice"]["ape_mean"] / tr["constant"]["ape_mean"]))
        failed = sum(m < 0 or r > 1.25 for m, r in rows)
        cells.append(f"{failed} of {len(rows)} fail; APE {sum(r for _, r in rows) / len(rows):.2f}; "
                     f"LL margin ≥ {min(m for m, _ in rows):+.2f}")
    lines.append(f"| {seed} | " + " | ".join(cells) + " |")
Path("results/seed-spread.md").write_text("\n".join(lines) + "\n")
print("\n".join(lines))
PY
