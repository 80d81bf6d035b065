#!/usr/bin/env bash
# Simulates visual-odometry loops and scores a trained run on each: `dice eval`
# (constant, the raw Cramér–Rao bound, the scaled bound, CELLO, dice, dice with
# the guard, dice with the scaled bound as one more member, both plus the robust
# shift's δδᵀ (cramer-rao+shift, dice+cramer-rao+shift), each ensemble member alone, LL per class of frames) and `dice trajectory` (Eq. 17's loop closure with
# each method's covariances, and a class oracle), as JSON under
# OUT/SCENARIO-SEED-FLOOR/.
# --data-from SCORED copies each loop's simulated data from SCORED/LOOP (another run's
# scoring of the same loops) where it holds N frames, instead of simulating it again: the
# simulation is deterministic in the scenario, seed, floor and N.
# --rest REST adds REST's headline, a run trained on e − δ, as rest+cramer-rao+shift
# (experiments/vo-sim/score-rest-run.sh).
# Usage: experiments/vo-sim/score-loops.sh [--data-from SCORED] [--rest REST] RUN OUT N SCENARIO:SEED:FLOOR...
#   e.g. experiments/vo-sim/score-loops.sh runs/paper/run runs/fresh 500 dynamic:901:7 white-wall:902:8
set -euo pipefail
cd "$(dirname "$0")/../.."
from= rest=
while [[ "${1:-}" == --data-from || "${1:-}" == --rest ]]; do
    if [[ $1 == --data-from ]]; then from=$2; else rest=$2; fi
    shift 2
done
run=$1 out=$2 n=$3
shift 3
dice=target/release/dice
mkdir -p "$out"
for loop in "$@"; do
    IFS=: read -r scenario seed floor <<< "$loop"
    dir="$out/$scenario-$seed-$floor"
    rm -rf "$dir"
    mkdir -p "$dir"
    simulated=$from/$scenario-$seed-$floor
    if [[ -n "$from" && -f "$simulated/data/labels.csv" && $(wc -l < "$simulated/data/labels.csv") == $((n + 1)) ]]; then
        cp -a "$simulated/data" "$simulated/sensor.txt" "$dir/"
    else
        "$dice" simulate vo --out "$dir/data" --scenario "$scenario" --n "$n" --seed "$seed" --floor-seed "$floor" > "$dir/sensor.txt"
    fi
    "$dice" eval --model "$run" --data "$dir/data" --guard --group-by class --each-member \
        --baseline "constant,file:$dir/data/cramer-rao.csv,cramer-rao,dice+cramer-rao,cramer-rao+shift,dice+cramer-rao+shift,cello" --json > "$dir/eval.json"
    # Not a method: each class's second moment E[eeᵀ] measured on this very loop, what a
    # covariance that knows only a frame's class gives (Table II's last row).
    python3 - "$dir/data" <<'ORACLE'
import csv, sys
d = sys.argv[1]
rows = list(csv.DictReader(open(f"{d}/labels.csv")))
pairs = [(i, j) for i in range(3) for j in range(i, 3)]
error = lambda r: [float(r[f"e{k}"]) for k in range(3)]
second = {}
for c in {r["class"] for r in rows}:
    es = [error(r) for r in rows if r["class"] == c]
    second[c] = [sum(e[i] * e[j] for e in es) / len(es) for i, j in pairs]
with open(f"{d}/tum/class-oracle.csv", "w") as out:
    out.write("frame," + ",".join(f"cov_{i}_{j}" for i, j in pairs) + "\n")
    for r in rows:
        out.write(r["frame"].replace("frames/", "rgb/") + "," + ",".join(f"{v:e}" for v in second[r["class"]]) + "\n")
ORACLE
    "$dice" trajectory --model "$run" --data "$dir/data/tum" \
        --baseline "constant,file:$dir/data/tum/cramer-rao.csv,cramer-rao,dice+cramer-rao,cramer-rao+shift,dice+cramer-rao+shift,cello,file:$dir/data/tum/class-oracle.csv" \
        --plot "$dir/fig7.png" --json > "$dir/trajectory.json"
    if [[ -n "$rest" ]]; then bash experiments/vo-sim/score-rest-run.sh "$rest" "$dir"; fi
    echo "scored $scenario loop $seed (floor $floor)"
done
