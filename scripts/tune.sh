#!/usr/bin/env bash
# A lever measured on the TUNING loops only (never the test loops): trains each
# config given on the training set that scripts/reproduce-paper.sh made, scores it
# on the same tuning loops (scripts/score-loops.sh), and writes results/tuning.md
# comparing it with configs/vo.json's run there: per scenario the mean LL, the
# worst-decile LL and the APE ratio to the constant over the tuning loops. The
# table lists every variant measured so far in WORKDIR (with no VARIANT given,
# it is only rewritten).
# A variant may add training sets: CONFIG+SCENARIO:SEED[:FLOOR],… trains on
# reproduce-paper's training set plus those sets (on floor 7, as the others, unless
# FLOOR is given).
# Usage: scripts/tune.sh [WORKDIR] VARIANT...   (WORKDIR: reproduce-paper's, default runs/paper)
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/training-sets.sh
work=runs/paper
if [[ -d "${1:-}" ]]; then work=$1; shift; fi
[[ -f "$work/train/labels.csv" && -d "$work/tuning" ]] || { echo "run scripts/reproduce-paper.sh first ($work)" >&2; exit 1; }
cargo build --release -q --workspace --all-targets
dice=target/release/dice
loops=$(ls "$work/tuning")
n_test=$(($(wc -l < "$work/tuning/$(echo "$loops" | head -1)/data/labels.csv") - 1))
specs=$(for l in $loops; do IFS=- read -r -a p <<< "$l"; n=${#p[@]}; echo "$(IFS=-; echo "${p[*]:0:n-2}"):${p[n-2]}:${p[n-1]}"; done)
n_train=$(($(wc -l < "$work/train/static/labels.csv") - 1))
for variant in "$@"; do
    cfg=${variant%%+*}
    name=$(basename "$cfg" .json)
    train="$work/train"
    [[ "$variant" == *+* ]] && extra=${variant#*+} && name="$name+${extra//[:,]/-}"
    rm -rf "$work/tune-$name"
    if [[ "$variant" == *+* ]]; then
        train="$work/tune-$name/train"
        mkdir -p "$train"
        cp -al "$work/train/." "$train/"  # hard links: the frames stay inside the data set
        # The two files appended to are copies, never the hard-linked originals.
        rm "$train/labels.csv" "$train/cramer-rao.csv"
        cp "$work/train/labels.csv" "$work/train/cramer-rao.csv" "$train/"
        for set in ${extra//,/ }; do
            IFS=: read -r scenario seed floor <<< "$set"
            "$dice" simulate vo --out "$train/extra-$seed" --scenario "$scenario" --n "$n_train" --seed "$seed" \
                --floor-seed "${floor:-7}" > /dev/null
            append_set "$train/extra-$seed" "extra-$seed" "$train"
        done
    fi
    "$dice" train --config "$cfg" --data "$train" --out "$work/tune-$name/run"
    # shellcheck disable=SC2086
    bash scripts/score-loops.sh "$work/tune-$name/run" "$work/tune-$name/tuning" "$n_test" $specs
done
python3 - "$work" <<'PY'
import json, sys
from pathlib import Path
work = Path(sys.argv[1])
variants = sorted(d.name[len("tune-"):] for d in work.glob("tune-*") if (d / "tuning").is_dir())
runs = [("configs/vo.json", work / "tuning")] + [(v, work / f"tune-{v}" / "tuning") for v in variants]
scenarios = ["dynamic", "white-wall", "unseen-dynamic"]
def stats(d):
    out = {s: [] for s in scenarios}
    for loop in sorted(d.iterdir()):
        ev = {m["method"]: m for m in json.load(open(loop / "eval.json"))["methods"]}
        tr = {m["method"]: m for m in json.load(open(loop / "trajectory.json"))["methods"]}
        s = loop.name.rsplit("-", 2)[0]
        out[s].append((ev["dice"]["ll"] - ev["constant"]["ll"], ev["dice"]["ll_worst_decile"] - ev["constant"]["ll_worst_decile"],
                       tr["dice"]["ape_mean"] / tr["constant"]["ape_mean"]))
    return out
lines = ["# Levers measured on the tuning loops", "",
         "Produced by `scripts/tune.sh`: each config trained on reproduce-paper's training set and scored on its",
         "tuning loops only. Per scenario, over the tuning loops: dice's mean LL minus the constant's (mean, worst",
         "loop), the same for the worst-decile LL, and the APE ratio dice/constant (mean, worst loop).", "",
         "| config | " + " | ".join(scenarios) + " |", "|---" * (len(scenarios) + 1) + "|"]
for cfg, d in runs:
    st = stats(d)
    cells = []
    for s in scenarios:
        v = st[s]
        ll = [x[0] for x in v]; wd = [x[1] for x in v]; ape = [x[2] for x in v]
        cells.append(f"LL {sum(ll)/len(ll):+.2f} ({min(ll):+.2f}); worst10 {sum(wd)/len(wd):+.2f} ({min(wd):+.2f}); APE {sum(ape)/len(ape):.2f} ({max(ape):.2f})")
    lines.append(f"| `{cfg}` | " + " | ".join(cells) + " |")
lines += ["", "Variant names: `NAME` is `configs/tuning/NAME.json`; `NAME+SCENARIO-SEED[-FLOOR]-…` is that config",
          "trained with those training sets added (floor 7 where none is named); `vo+…` was trained with the",
          "`configs/vo.json` of the time, three networks, now `configs/tuning/vo-ensemble-3.json`."]
Path("results/tuning.md").write_text("\n".join(lines) + "\n")
print("\n".join(lines))
PY
