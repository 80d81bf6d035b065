#!/usr/bin/env bash
# The real-sensor protocol on any sequence folder dice reads (TUM, KITTI, EuRoC, or a
# labelled data set) that holds an estimate: its samples cut into FOLDS contiguous
# blocks (default 3, thirds), and for each block a network trained on the others
# (configs/real.json, or --config FILE; its validation split is drawn inside those
# training blocks) and
# scored on the held block alone, never seen in training or in any choice:
#   - `dice eval`: LL, worst decile, NEES and χ² coverage of dice, the constant and
#     CELLO, and where the folder has the odometry's cramer-rao.csv (and
#     robust-shift.csv) the scaled bound, c·B + δδᵀ and the headline mixtures;
#   - `dice trajectory`: Eq. 17 closed over the held block with the truth's motion
#     between its ends as s*, each method's APE as a ratio to the constant's.
# With --pretrained RUN --first N, the paper's protocol instead (Sec. V-D, Table I's
# TUM row): RUN (trained on another sequence) fine-tuned on the first N samples, scored
# on the rest, beside the same config trained from scratch on those N samples
# (`dice (from scratch)`: what the pre-training gives).
# Writes OUT/fold-K/{eval,trajectory}.json, OUT/real.json (per fold, per method) and
# OUT/real.md (the table, the spread over folds and a one-line verdict computed
# from them). Nothing is chosen here: the config and what is scored are fixed before
# any block is scored.
# --baseline LIST scores more methods beside those (a comma-separated list, as `dice eval
# --baseline` takes it, e.g. constant+ar1); every method's sequence LL is in real.json.
# Usage: scripts/reproduce-real.sh SEQUENCE OUT [--folds K | --pretrained RUN --first N] [--full-motion] [--config FILE]
#        [--baseline LIST]   (DICE_BIN: a built dice)
set -euo pipefail
cd "$(dirname "$0")/.."
usage="usage: scripts/reproduce-real.sh SEQUENCE OUT [--folds K | --pretrained RUN --first N] [--full-motion] [--config FILE] [--baseline LIST]"
[[ $# -ge 2 ]] || { echo "$usage" >&2; exit 2; }
seq=$1 out=$2
shift 2
folds=3 motion=() pretrained="" first="" config=configs/real.json extra=""
while [[ $# -gt 0 ]]; do
    case $1 in
        --folds) folds=$2; shift 2 ;;
        --pretrained) pretrained=$2; shift 2 ;;
        --first) first=$2; shift 2 ;;
        --full-motion) motion=(--full-motion); shift ;;
        --config) config=$2; shift 2 ;;
        --baseline) extra=$2; shift 2 ;;
        *) echo "reproduce-real.sh: unknown option $1" >&2; exit 2 ;;
    esac
done
[[ -e $out ]] && { echo "reproduce-real.sh: $out exists; give a new folder" >&2; exit 2; }
[[ -z $pretrained && -z $first || -n $pretrained && -n $first ]] || { echo "$usage" >&2; exit 2; }
# target/release/dice, as the README's Install builds it, or the binary DICE_BIN names.
if [[ -z ${DICE_BIN:-} ]]; then cargo build --release -q --workspace; fi
dice=${DICE_BIN:-target/release/dice}
n=$("$dice" labels --data "$seq" "${motion[@]}" | tail -n +2 | wc -l)
# Each part as "TRAIN HELD" (sample ranges): the folds, or the paper's one split.
parts=()
if [[ -n $pretrained ]]; then
    (( first > 0 && first < n )) || { echo "reproduce-real.sh: --first $first: $seq has $n samples" >&2; exit 1; }
    folds=1 parts=("0..$first $first..$n")
else
    (( n >= 3 * folds )) || { echo "reproduce-real.sh: $seq has $n samples, too few for $folds folds" >&2; exit 1; }
    for ((k = 0; k < folds; k++)); do
        a=$((k * n / folds)) b=$(((k + 1) * n / folds)) train=""
        ((a > 0)) && train="0..$a"
        ((b < n)) && train="${train:+$train,}$b.."
        parts+=("$train $a..$b")
    done
fi
baselines=constant,cello
# The odometry's own bound and shift are planar; scored where the folder has them, and the
# networks' mixtures with them unless the config is a sequence model's (method dice only).
sequence_model=$(python3 -c 'import json, sys; print(json.load(open(sys.argv[1])).get("network", {}).get("carry_over", False))' "$config")
if [[ ${#motion[@]} == 0 && -f $seq/cramer-rao.csv ]]; then
    baselines+=,cramer-rao
    [[ $sequence_model == True ]] || baselines+=,dice+cramer-rao
    if [[ -f $seq/robust-shift.csv ]]; then
        baselines+=,cramer-rao+shift
        [[ $sequence_model == True ]] || baselines+=,dice+cramer-rao+shift
    fi
fi
baselines+=${extra:+,$extra}
mkdir -p "$out"
start=$(date +%s)
for ((k = 0; k < folds; k++)); do
    read -r train held <<< "${parts[k]}"
    dir=$out/fold-$k
    mkdir -p "$dir"
    echo "fold $k: training on samples $train, scoring $held" >&2
    fit=(--config "$config" --data "$seq" --frames "$train" "${motion[@]}")
    methods=$baselines
    if [[ -n $pretrained ]]; then
        "$dice" fine-tune --model "$pretrained" "${fit[@]}" --out "$dir/run" > /dev/null
        "$dice" train "${fit[@]}" --out "$dir/scratch" > /dev/null
        "$dice" predict --model "$dir/scratch" "$seq" --frames "$held" "${motion[@]}" -o "$dir/scratch.csv"
        methods+=",file:$dir/scratch.csv"
    else
        "$dice" train "${fit[@]}" --out "$dir/run" > /dev/null
    fi
    "$dice" eval --model "$dir/run" --data "$seq" --frames "$held" "${motion[@]}" --baseline "$methods" --json \
        > "$dir/eval.json"
    "$dice" trajectory --model "$dir/run" --data "$seq" --frames "$held" "${motion[@]}" --baseline "$methods" \
        --json > "$dir/trajectory.json"
    echo "$held" > "$dir/held.txt"
done
seconds=$(($(date +%s) - start))
python3 - "$out" "$folds" "$seq" "$seconds" "$config" <<'PY'
import json, statistics, sys
from pathlib import Path

out, folds, seq, seconds, config = Path(sys.argv[1]), int(sys.argv[2]), sys.argv[3], sys.argv[4], sys.argv[5]
rows = []
for k in range(folds):
    d = out / f"fold-{k}"
    ev = {m["method"]: m for m in json.loads((d / "eval.json").read_text())["methods"]}
    tr = {m["method"]: m for m in json.loads((d / "trajectory.json").read_text())["methods"]}
    held = (d / "held.txt").read_text().strip()
    for name, m in ev.items():
        t = tr.get(name)
        rows.append({"fold": k, "held": held, "method": "dice (from scratch)" if name.startswith("file:") else name, "n": m["n"], "ll": m["ll"],
                     "sequence_ll": m["sequence_ll"], "ll_worst_decile": m["ll_worst_decile"], "nees": m["nees"], "coverage": m["coverage"],
                     "ape_mean": t and t["ape_mean"], "converged": t and t["converged"],
                     "ape_ratio": t and t["ape_mean"] / tr["constant"]["ape_mean"]})
    rows.append({"fold": k, "held": held, "method": "odometry", "ape_mean": tr["odometry"]["ape_mean"],
                 "ape_ratio": tr["odometry"]["ape_mean"] / tr["constant"]["ape_mean"]})
(out / "real.json").write_text(json.dumps({"sequence": seq, "folds": folds, "config": config, "rows": rows}, indent=2) + "\n")

methods = list(dict.fromkeys(r["method"] for r in rows if r["method"] != "odometry"))
def cell(v, fmt):
    return "-" if v is None else format(v, fmt)
lines = [f"# The real-sensor protocol on {seq}", "",
         f"{folds} contiguous folds; each scored by a network trained on the others ({config}).", "",
         "| fold | held | method | n | LL | LL worst 10 % | NEES | cov95 | APE (m) | APE / constant |",
         "|---|---|---|---|---|---|---|---|---|---|"]
for r in rows:
    if r["method"] == "odometry":
        lines.append(f"| {r['fold']} | {r['held']} | odometry (no closure) | | | | | | {r['ape_mean']:.4f} | {r['ape_ratio']:.2f} |")
        continue
    lines.append(f"| {r['fold']} | {r['held']} | {r['method']} | {r['n']} | {r['ll']:.3f} | {r['ll_worst_decile']:.3f} | "
                 f"{r['nees']:.2f} | {r['coverage'][1]:.3f} | {cell(r['ape_mean'], '.4f')} | {cell(r['ape_ratio'], '.2f')} |")
lines += ["", "Over the folds (mean ± standard deviation):", "", "| method | LL | LL − constant's | APE / constant |", "|---|---|---|---|"]
by = lambda m: [r for r in rows if r["method"] == m]
const = {r["fold"]: r["ll"] for r in by("constant")}
def spread(v):
    return f"{statistics.mean(v):.3f} ± {statistics.stdev(v):.3f}" if len(v) > 1 else f"{v[0]:.3f}"
for m in methods:
    rs = by(m)
    lines.append(f"| {m} | {spread([r['ll'] for r in rs])} | {spread([r['ll'] - const[r['fold']] for r in rs])} | "
                 f"{spread([r['ape_ratio'] for r in rs if r['ape_ratio'] is not None])} |")
gain = {m: [r["ll"] - const[r["fold"]] for r in by(m)] for m in methods}
cello = {r["fold"]: r["ll"] for r in by("cello")}
beats = sum(g > 0 for g in gain["dice"])
over_cello = [r["ll"] - cello[r["fold"]] for r in by("dice")]
verdict = (f"verdict: dice's LL is above the constant covariance's on {beats} of {folds} held folds "
           f"(by {statistics.mean(gain['dice']):+.3f} nats a sample on average, from {min(gain['dice']):+.3f} to "
           f"{max(gain['dice']):+.3f}) and {statistics.mean(over_cello):+.3f} nats from CELLO's on average")
lines += ["", verdict, f"(training and scoring took {seconds} s)"]
(out / "real.md").write_text("\n".join(lines) + "\n")
print("\n".join(lines))
PY
