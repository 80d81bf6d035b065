#!/usr/bin/env bash
# The sequence model (issue 47, configs/vo-seq.json) against per-frame dice (configs/vo.json)
# on the simulated study's loops, under the rule of experiments/vo-sim/sequence-model.md,
# committed before any loop was scored:
#   tuning: the 22 tuning loops, training seed 0 -> results/sequence-model-tuning.md, with
#           the rule's verdict;
#   test, final: the 12 test loops, or the recorded final draw final-1, once the verdict is
#           recorded, for each SEED given (the rule: 0 1 2) -> results/sequence-model-GROUP.md.
# Each run is configs/vo-seq.json trained on experiments/vo-sim/reproduce-paper.sh's training
# set (seeds 101–104, floor 7) with --seed SEED; per-frame dice with seed 0 is the full
# study's (results/loops.md, whose constant LL each loop must match), with another seed
# configs/vo.json trained here the same way. Each loop is scored by `dice eval` (per-frame
# LL, sequence LL) and `dice trajectory` (Eq. 17, the sequence model with its whitened
# residuals), beside the constant and constant+ar1.
# A later candidate (experiments/vo-sim/sequence-model.md says which, and why) is CONFIG=FILE
# NAME=NAME: its runs are run-NAME-SEED, its reports results/sequence-model-NAME-GROUP.md.
# Usage: experiments/vo-sim/sequence-model.sh GROUP [SEED...]   (WORK=DIR, default runs/sequence-model;
#        DICE=PATH uses that binary instead of building target/release/dice)
set -euo pipefail
cd "$(dirname "$0")/../.."
source experiments/vo-sim/training-sets.sh
group=$1
shift
seeds=("${@:-0}")
work=${WORK:-runs/sequence-model}
config=${CONFIG:-configs/vo-seq.json} name=${NAME:-seq}
report=experiments/vo-sim/results/sequence-model-$group.md
[[ $name == seq ]] || report=experiments/vo-sim/results/sequence-model-$name-$group.md
dice=${DICE:-target/release/dice}
[[ -n "${DICE:-}" ]] || cargo build --release -q --workspace
case $group in
    tuning) loops=$tuning_loops ;;
    test) loops=$test_loops ;;
    final) loops=$(tail -n +2 experiments/vo-sim/results/final-draws/final-1.txt | tr '\n' ' ') ;;
    *) echo "GROUP is tuning, test or final, not $group" >&2; exit 2 ;;
esac
if [[ $group != tuning ]] && ! grep -q '^\*\*Step 3 scores' experiments/vo-sim/sequence-model.md; then
    echo "experiments/vo-sim/sequence-model.md does not yet say which candidate step 3 scores (every tuning verdict first)" >&2
    exit 1
fi
paper_training_set "$dice" "$work/train"
for seed in "${seeds[@]}"; do
    trained "$work/run-$name-$seed" ||
        "$dice" train --config "$config" --data "$work/train" --out "$work/run-$name-$seed" --seed "$seed"
    [[ $seed == 0 ]] || trained "$work/run-vo-$seed" ||
        "$dice" train --config configs/vo.json --data "$work/train" --out "$work/run-vo-$seed" --seed "$seed"
done
for loop in $loops; do
    IFS=: read -r scenario seed floor <<< "$loop"
    data=$work/loops/$group/$scenario-$seed-$floor/data
    [[ -d "$data/frames" ]] ||
        "$dice" simulate vo --out "$data" --scenario "$scenario" --n "$loop_frames" --seed "$seed" --floor-seed "$floor" > /dev/null
    for s in "${seeds[@]}"; do
        for kind in "$name" vo; do
            [[ $kind == vo && $s == 0 ]] && continue
            out=$work/loops/$group/$scenario-$seed-$floor/$kind-$s
            [[ -f "$out/trajectory.json" ]] && continue
            mkdir -p "$out"
            "$dice" eval --model "$work/run-$kind-$s" --data "$data" --baseline constant,constant+ar1 --json > "$out/eval.json"
            "$dice" trajectory --model "$work/run-$kind-$s" --data "$data/tum" --baseline constant,constant+ar1 \
                --json > "$out/trajectory.tmp"
            mv "$out/trajectory.tmp" "$out/trajectory.json"
        done
    done
    echo "scored $group $scenario loop $seed (floor $floor)"
done
"$(numpy_python)" experiments/vo-sim/sequence_table.py "$work/loops/$group" experiments/vo-sim/results/loops.md \
    "$report" "$name"
