#!/usr/bin/env bash
# A larger ensemble, measured on the tuning loops only: the mean covariance of the
# trainings of configs/vo.json with seed 0 (reproduce-paper's run) and each SEED of
# scripts/seed-spread.sh (five networks each), against each training alone. Every
# training predicts every tuning loop; the pooled prediction is the mean of their
# covariances (the mean over all their networks, as an ensemble's is); each is scored
# as a `file:` baseline by `dice eval` and `dice trajectory` beside the constant.
# Writes OUT/LOOP/{eval,trajectory}.json and results/seed-ensemble.md.
# Usage: scripts/seed-ensemble.sh [WORKDIR] SEED...   (WORKDIR: reproduce-paper's, default runs/paper)
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/training-sets.sh
work=runs/paper
if [[ -d "${1:-}" ]]; then work=$1; shift; fi
[[ $# -ge 1 ]] || { echo "name the seeds whose runs scripts/seed-spread.sh trained" >&2; exit 1; }
cargo build --release -q --workspace  # target/release/dice, as the README's Install builds it
dice=target/release/dice
out=$work/seed-ensemble
runs=("0:$work/run")
for seed in "$@"; do
    trained "$work/seed-$seed/run" || { echo "no $work/seed-$seed/run: run scripts/seed-spread.sh $seed" >&2; exit 1; }
    runs+=("$seed:$work/seed-$seed/run")
done
for loop in "$work"/tuning/*-[0-9]*-[0-9]*/; do
    name=$(basename "$loop")
    dir=$out/$name
    mkdir -p "$dir"
    for r in "${runs[@]}"; do
        "$dice" predict --model "${r#*:}" "$loop/data" -o "$dir/seed-${r%%:*}.csv"
    done
    python3 - "$dir" "$@" <<'PY'
import csv, sys
from pathlib import Path
d, seeds = Path(sys.argv[1]), ["0"] + sys.argv[2:]
tables = [list(csv.DictReader(open(d / f"seed-{s}.csv"))) for s in seeds]
header = list(tables[0][0].keys())
def write(path, rows):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)
pooled = []
for rows in zip(*tables):
    assert len({r["frame"] for r in rows}) == 1, "the runs predicted different frames"
    pooled.append([rows[0]["frame"]] + [repr(sum(float(r[c]) for r in rows) / len(rows)) for c in header[1:]])
write(d / "pooled.csv", pooled)
# The same covariances keyed by the TUM sequence's frame names, for `dice trajectory`.
for s in seeds + ["pooled"]:
    name = f"seed-{s}" if s != "pooled" else "pooled"
    rows = list(csv.reader(open(d / f"{name}.csv")))[1:]
    write(d / f"{name}-tum.csv", [[r[0].replace("frames/", "rgb/", 1)] + r[1:] for r in rows])
PY
    labels=constant tum=constant
    for s in "${runs[@]%%:*}" pooled; do
        [[ $s == pooled ]] && f=$dir/pooled || f=$dir/seed-$s
        labels+=",file:$f.csv" tum+=",file:$f-tum.csv"
    done
    "$dice" eval --model "$work/run" --data "$loop/data" --baseline "$labels" --json > "$dir/eval.json"
    "$dice" trajectory --model "$work/run" --data "$loop/data/tum" --baseline "$tum" --json > "$dir/trajectory.json"
    echo "scored $name"
done
python3 - "$out" "$@" <<'PY'
import json, sys
from pathlib import Path
out, seeds = Path(sys.argv[1]), ["0"] + sys.argv[2:]
predictors = [(f"training seed {s}", f"seed-{s}") for s in seeds] + [(f"pooled, seeds {', '.join(seeds)}", "pooled")]
scenarios = ["dynamic", "white-wall", "unseen-dynamic"]
def scores(loop, stem):
    ev = {Path(m["method"]).stem if m["method"].startswith("file:") else m["method"]: m for m in json.load(open(loop / "eval.json"))["methods"]}
    tr = {Path(m["method"]).stem if m["method"].startswith("file:") else m["method"]: m for m in json.load(open(loop / "trajectory.json"))["methods"]}
    return ev[stem]["ll"] - ev["constant"]["ll"], tr[f"{stem}-tum"]["ape_mean"] / tr["constant"]["ape_mean"]
lines = ["# A larger ensemble: trainings pooled across seeds, on the tuning loops", "",
         "Produced by `scripts/seed-ensemble.sh`: configs/vo.json trained with each seed (five networks each;",
         "seed 0 is reproduce-paper's run), and the mean of their covariances, scored on reproduce-paper's",
         "tuning loops only. Per scenario: the loops failing the bar (mean LL below the constant's, or the",
         "loop-closed APE above 1.25 times the constant's), the mean APE ratio to the constant, and the",
         "smallest margin of the mean LL over the constant's.", "",
         "| predictor | " + " | ".join(scenarios) + " | loops failing |", "|---" * (len(scenarios) + 2) + "|"]
for label, stem in predictors:
    cells, failing = [], []
    for s in scenarios:
        rows = [(loop.name, *scores(loop, stem)) for loop in sorted(out.glob(f"{s}-[0-9]*-[0-9]*"))]
        bad = [(n, m, r) for n, m, r in rows if m < 0 or r > 1.25]
        failing += [f"{n} ({'LL ' + format(m, '+.2f') if m < 0 else ''}{', ' if m < 0 and r > 1.25 else ''}{'APE ' + format(r, '.2f') if r > 1.25 else ''})" for n, m, r in bad]
        cells.append(f"{len(bad)} of {len(rows)} fail; APE {sum(r for *_, r in rows) / len(rows):.2f}; "
                     f"LL margin ≥ {min(m for _, m, _ in rows):+.2f}")
    lines.append(f"| {label} | " + " | ".join(cells) + f" | {len(failing)}: {', '.join(failing) or '–'} |")
Path("results/seed-ensemble.md").write_text("\n".join(lines) + "\n")
print("\n".join(lines))
PY
