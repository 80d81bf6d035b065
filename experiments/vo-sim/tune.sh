#!/usr/bin/env bash
# A lever measured on the TUNING loops only (never the test loops): trains each
# config given on the training set that experiments/vo-sim/reproduce-paper.sh made, scores it
# on the same tuning loops (experiments/vo-sim/score-loops.sh), and writes experiments/vo-sim/results/tuning.md
# comparing it with configs/vo.json's run there: per scenario the mean LL, the
# worst-decile LL and the APE ratio to the constant over the tuning loops. The
# table lists every variant measured so far in WORKDIR (with no VARIANT given,
# it is only rewritten).
# A variant may add training sets: CONFIG+SCENARIO:SEED[:FLOOR],… trains on
# reproduce-paper's training set plus those sets (on floor 7, as the others, unless
# FLOOR is given).
# Usage: experiments/vo-sim/tune.sh [--out FILE] [WORKDIR] VARIANT...   (WORKDIR: reproduce-paper's,
#        default runs/paper; FILE: the table, default experiments/vo-sim/results/tuning.md)
set -euo pipefail
cd "$(dirname "$0")/../.."
source experiments/vo-sim/training-sets.sh
table=experiments/vo-sim/results/tuning.md
if [[ "${1:-}" == "--out" ]]; then table=$2; shift 2; fi
work=runs/paper
if [[ -d "${1:-}" ]]; then work=$1; shift; fi
[[ -f "$work/train/labels.csv" && -d "$work/tuning" ]] || { echo "run experiments/vo-sim/reproduce-paper.sh first ($work)" >&2; exit 1; }
cargo build --release -q --workspace  # target/release/dice, as the README's Install builds it
dice=target/release/dice
n_test=$(loop_length "$work/tuning")
specs=$(loop_specs "$work/tuning")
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
        # The files appended to are copies, never the hard-linked originals.
        for f in labels.csv cramer-rao.csv robust-shift.csv; do
            rm -f "$train/$f"
            if [[ -f "$work/train/$f" ]]; then cp "$work/train/$f" "$train/"; fi
        done
        for set in ${extra//,/ }; do
            IFS=: read -r scenario seed floor <<< "$set"
            "$dice" simulate vo --out "$train/extra-$seed" --scenario "$scenario" --n "$n_train" --seed "$seed" \
                --floor-seed "${floor:-7}" > /dev/null
            append_set "$train/extra-$seed" "extra-$seed" "$train"
        done
    fi
    "$dice" train --config "$cfg" --data "$train" --out "$work/tune-$name/run"
    # shellcheck disable=SC2086
    bash experiments/vo-sim/score-loops.sh "$work/tune-$name/run" "$work/tune-$name/tuning" "$n_test" $specs
done
# The table: configs/vo.json's run, then every variant measured so far in WORKDIR.
# Outside runs/paper, every row says whose training set it was trained on.
on=""
[[ $work == runs/paper ]] || on=" on $work's training set"
rows=("\`configs/vo.json\`$on=$work/tuning")
for d in "$work"/tune-*/tuning; do
    if [[ -d "$d" ]]; then rows+=("\`$(basename "$(dirname "$d")" | sed 's/^tune-//')\`$on=$d"); fi
done
python3 experiments/vo-sim/tuning_table.py "$table" "Levers measured on the tuning loops" "${rows[@]}"
cat >> "$table" <<'LEGEND'

Variant names: `NAME` is `configs/tuning/NAME.json`; `NAME+SCENARIO-SEED[-FLOOR]-…` is that config
trained with those training sets added (floor 7 where none is named).
LEGEND
