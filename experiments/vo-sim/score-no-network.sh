#!/usr/bin/env bash
# Scores the methods without a network that share the headline's inputs (issue 43, item 3)
# on every loop of the protocol: the tuning loops, the test loops and each recorded final
# draw (experiments/vo-sim/results/final-draws/), each simulated afresh at loop_frames frames:
# - cramer-rao+shift, c·B + δδᵀ, with c the bound's factor fitted on e (configs/vo.json's run);
# - c_rest·B + δδᵀ: the headline ½(R_rest + c_rest·B) + δδᵀ without its networks, c_rest
#   fitted on the rest e − δ (configs/vo-rest.json's run), scored as a covariance file;
# - z_robust+constant: the odometry's robust re-estimate z_robust = z − δ chained and closed
#   with the constant covariance (Eq. 17), its APE against the constant's on z;
# - on the tuning loops only, constant+ar1 (issue 47): the constant's carry-over model, its
#   sequence LL and its loop closure with the whitened residuals, beside the constant's.
# None of them reads a network's output: the constant, c and c_rest are what `dice train`
# fits on the training split before the first epoch, so both runs train one epoch. The
# constant's LL on each loop is checked against the one experiments/vo-sim/results/loops.md
# recorded from the full runs (the same loop, training split and constant), and the table
# (experiments/vo-sim/results/no-network.md) puts the headline's recorded APE ratio beside;
# constant+ar1's is experiments/vo-sim/results/carry-over-tuning.md.
# Usage: experiments/vo-sim/score-no-network.sh [WORKDIR]   (default runs/no-network;
#        DICE=PATH uses that binary instead of building target/release/dice)
set -euo pipefail
cd "$(dirname "$0")/../.."
source experiments/vo-sim/training-sets.sh
work=${1:-runs/no-network}
dice=${DICE:-target/release/dice}
[[ -n "${DICE:-}" ]] || cargo build --release -q --workspace
paper_training_set "$dice" "$work/train"
for cfg in vo vo-rest; do
    trained "$work/run-$cfg" ||
        "$dice" train --config "configs/$cfg.json" --data "$work/train" --out "$work/run-$cfg" --epochs 1 > /dev/null
done
py=$(numpy_python)
groups=("tuning:$tuning_loops" "test:$test_loops")
for record in experiments/vo-sim/results/final-draws/*.txt; do
    groups+=("$(basename "$record" .txt):$(tail -n +2 "$record" | tr '\n' ' ')")
done
# c from configs/vo.json's run (fitted on e), c_rest from configs/vo-rest.json's (on e − δ).
c=$("$py" -c 'import json, sys; print(json.load(open(sys.argv[1]))["scale"])' "$work/run-vo/cramer-rao.json")
c_rest=$("$py" -c 'import json, sys; print(json.load(open(sys.argv[1]))["scale"])' "$work/run-vo-rest/cramer-rao-rest.json")
for g in "${groups[@]}"; do
    group=${g%%:*}
    # constant+ar1 (issue 47's carry-over baseline) on the tuning loops only: no choice has used it yet.
    ar1=
    [[ $group == tuning ]] && ar1=,constant+ar1
    # The methods, with the covariance files of the loop's folder DIR (frames/ or rgb/ keys).
    methods() { echo "constant,cramer-rao+shift,file:$1/c-shift.csv,file:$1/c-rest-shift.csv$ar1"; }
    for loop in ${g#*:}; do
        IFS=: read -r scenario seed floor <<< "$loop"
        dir=$work/loops/$group/$scenario-$seed-$floor
        [[ -f "$dir/robust-trajectory.json" ]] && continue
        rm -rf "$dir"
        mkdir -p "$dir"
        "$dice" simulate vo --out "$dir/data" --scenario "$scenario" --n "$loop_frames" --seed "$seed" --floor-seed "$floor" > /dev/null
        # c·B + δδᵀ written out as dice's cramer-rao+shift computes it (the table checks the two
        # agree), and c_rest·B + δδᵀ the same way.
        "$py" experiments/vo-sim/bound_plus_shift.py "$dir/data" "$c" c-shift.csv
        "$py" experiments/vo-sim/bound_plus_shift.py "$dir/data" "$c_rest" c-rest-shift.csv
        "$dice" eval --model "$work/run-vo" --data "$dir/data" --baseline "$(methods "$dir/data")" --json > "$dir/eval.json"
        "$dice" trajectory --model "$work/run-vo" --data "$dir/data/tum" --baseline "$(methods "$dir/data/tum")" \
            --json > "$dir/trajectory.json"
        "$py" experiments/vo-sim/robust_estimate.py "$dir/data/tum" "$dir/robust-tum"
        "$dice" trajectory --model "$work/run-vo" --data "$dir/robust-tum" --baseline constant --json > "$dir/robust-trajectory.tmp"
        mv "$dir/robust-trajectory.tmp" "$dir/robust-trajectory.json"
        rm -rf "$dir/data/frames" "$dir/data/tum/rgb" "$dir/robust-tum/rgb"  # 23 MB a loop; the reports and labels stay
        echo "scored $group $scenario loop $seed (floor $floor)"
    done
done
"$py" experiments/vo-sim/no_network_table.py "$work/loops" experiments/vo-sim/results/loops.md \
    experiments/vo-sim/results/no-network.md experiments/vo-sim/results/carry-over-tuning.md
