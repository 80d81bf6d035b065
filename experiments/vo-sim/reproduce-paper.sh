#!/usr/bin/env bash
# The paper's experiment (Sec. V, Tables I and II) on the simulated visual-odometry
# sensor, under a protocol that cannot tune on its test data:
# - training sets of the static, white-wall and dynamic (two) scenarios, one floor
#   (seeds 101–104, floor 7), merged into one labelled data set with its Cramér–Rao
#   bounds and robust shifts, trained with configs/vo.json (the networks learn the
#   covariance of the error e, the paper's method) and with configs/vo-rest.json (the
#   same config, the networks learning that of the rest e − δ after the robust shift:
#   WORKDIR/run-rest, whose ½(R + c_rest·B) + δδᵀ, rest+cramer-rao+shift, is the headline,
#   chosen on the tuning loops by experiments/vo-sim/tune-rest-target.sh); with --crowded, a lever measured on the
#   tuning loops and not kept: the static and white-wall sets and four dynamic ones of
#   two thirds the size with a crossing every 20–60 frames (seeds 103–106, floors 7,
#   21, 22, 23), about 50 crossings over four floors instead of 18 on one;
# - TUNING loops, on which every choice of config, epochs and features is made:
#   per scenario (dynamic, white-wall, unseen-dynamic) seed 201–203 on floor 7 (the
#   loops earlier choices were judged on), seed 211–213 on floor 8, seed 221–223 on
#   floor 10, a fourth Dynamic loop, seed 224 on floor 11, and four more per scenario,
#   each on its own floor that no training set or other loop shows (Dynamic 231–234 on
#   floors 12–15, White-wall 241–244 on 16–19, Unseen-Dynamic 251–254 on 24–27);
# - TEST loops, drawn apart and reported, never looked at for a choice: per
#   scenario four, seeds 301–312, two on floor 7 and two on floor 9.
# Each loop is scored by experiments/vo-sim/score-loops.sh (`dice eval`, `dice trajectory`), the rest
# run's headline added by experiments/vo-sim/score-rest-run.sh.
# Tables I–III (experiments/vo-sim/results/table1.md …) report, per scenario, the mean over the test
# loops, the spread (min..max) and on how many loops each method beats the
# constant, and Fig. 7 (experiments/vo-sim/draw-fig7.sh) draws each scenario's first test loop;
# experiments/vo-sim/results/loops.md lists every loop, tuning and test, and the final loops of
# each freeze (WORKDIR/final*, kept across reruns and scored again with the new run).
# The loops' seeds are experiments/vo-sim/training-sets.sh's.
# Usage: experiments/vo-sim/reproduce-paper.sh [--quick] [--crowded] [--sets-only] [WORKDIR]   (default:
#        runs/paper, runs/paper-quick; with --crowded, runs/crowded, and only
#        experiments/vo-sim/results/tuning-crowded.md is written, against runs/paper's tuning loops; with
#        --sets-only, only WORKDIR/train, the training set, is made)
set -euo pipefail
cd "$(dirname "$0")/../.."
source experiments/vo-sim/training-sets.sh
quick=0 crowded=0 sets_only=0
if [[ "${1:-}" == "--quick" ]]; then quick=1; shift; fi
if [[ "${1:-}" == "--crowded" ]]; then crowded=1; shift; fi
if [[ "${1:-}" == "--sets-only" ]]; then sets_only=1; shift; fi
work=${1:-$( ((crowded)) && echo runs/crowded || { ((quick)) && echo runs/paper-quick || echo runs/paper; } )}
if (( quick )); then n_train=300; n_test=200; epochs=20; suffix=-quick
else n_train=1500; n_test=$loop_frames; epochs=100; suffix=; fi
cargo build --release -q --workspace  # target/release/dice, as the README's Install builds it
dice=target/release/dice
# Final draws (experiments/vo-sim/draw-final-loops.sh) outlive a rerun: their folders (a loop folder
# each, and drawn.txt) stay on disk, even if the rerun is stopped, and are scored again with
# the new run below, so that a rerun throws no draw away. Everything else goes.
# Draws recorded in experiments/vo-sim/results/final-draws/ are made again where the work folder lacks them
# (a clean clone), for the full run only.
if (( ! quick && ! crowded && ! sets_only )); then restore_final_draws "$work"; fi
finals=()
for f in "$work"/final*/; do
    if [[ -d "$f" ]]; then finals+=("${f%/}"); fi
done
if (( ${#finals[@]} && (sets_only || crowded) )); then
    echo "$work holds final draws ($work/final*), which --sets-only and --crowded would not score again: move them away or name another WORKDIR" >&2
    exit 1
fi
mkdir -p "$work"
find "$work" -mindepth 1 -maxdepth 1 ! -name 'final*' -exec rm -rf {} +
mkdir -p "$work/train" experiments/vo-sim/results
: > "$work/sensor.txt"
start=$(date +%s)
# People are the rarest lesson: two dynamic sets (two paths) at the default gap give 18
# crossings. --crowded: four dynamic sets, each on its own floor (7, 21, 22, 23: no
# tuning or test loop's), a crossing every 20–60 frames instead of 100–220.
n_dynamic=$((2 * n_train / 3))
if (( crowded )); then
    train_sets="static:static:101:7:$n_train:100..220 white-wall:white-wall:102:7:$n_train:100..220
                dynamic:dynamic:103:7:$n_dynamic:20..60 dynamic-2:dynamic:104:21:$n_dynamic:20..60
                dynamic-3:dynamic:105:22:$n_dynamic:20..60 dynamic-4:dynamic:106:23:$n_dynamic:20..60"
else
    train_sets="static:static:101:7:$n_train:100..220 white-wall:white-wall:102:7:$n_train:100..220
                dynamic:dynamic:103:7:$n_train:100..220 dynamic-2:dynamic:104:7:$n_train:100..220"
fi
for t in $train_sets; do
    IFS=: read -r name scenario seed floor n gap <<< "$t"
    echo "training set $name (floor $floor, crossing gap $gap):" >> "$work/sensor.txt"
    "$dice" simulate vo --out "$work/train/$name" --scenario "$scenario" --n "$n" --seed "$seed" \
        --floor-seed "$floor" --crossing-gap "$gap" | tee -a "$work/sensor.txt"
done
# One labelled data set of them all, frames named relative to it, with its Cramér–Rao bounds
# and robust shifts.
for t in $train_sets; do
    append_set "$work/train/${t%%:*}" "${t%%:*}" "$work/train"
done
simulated=$(date +%s)
if (( sets_only )); then exit 0; fi
rest=()
"$dice" train --config configs/vo.json --data "$work/train" --out "$work/run" --epochs "$epochs"
if (( ! crowded )); then
    "$dice" train --config configs/vo-rest.json --data "$work/train" --out "$work/run-rest" --epochs "$epochs"
    rest=(--rest "$work/run-rest")
fi
trained=$(date +%s)
# shellcheck disable=SC2086 # the loop lists are words
bash experiments/vo-sim/score-loops.sh "${rest[@]}" "$work/run" "$work/tuning" "$n_test" $tuning_loops
# A lever measured on the tuning loops, not kept: its test loops are not drawn. Its tuning
# loops against the one-floor run's, where that run is there (experiments/vo-sim/results/tuning-crowded.md).
if (( crowded )); then
    if [[ -d runs/paper/tuning ]]; then
        python3 experiments/vo-sim/tuning_table.py experiments/vo-sim/results/tuning-crowded.md \
            "The one-floor and the crowded training sets, measured on the 22 tuning loops" \
            "one floor, two dynamic sets (\`reproduce-paper.sh\`, kept)=runs/paper/tuning" \
            "four dynamic sets on four floors, a crossing every 20–60 frames (\`reproduce-paper.sh --crowded\`)=$work/tuning"
    fi
    exit 0
fi
# shellcheck disable=SC2086
bash experiments/vo-sim/score-loops.sh "${rest[@]}" "$work/run" "$work/test" "$n_test" $test_loops
for final in "${finals[@]}"; do
    # shellcheck disable=SC2046 # the loop list is words
    bash experiments/vo-sim/score-loops.sh "${rest[@]}" "$work/run" "$final" "$n_test" $(loop_specs "$final")
done
bash experiments/vo-sim/draw-fig7.sh "$work"
python3 experiments/vo-sim/paper_tables.py "$work" "$suffix" "$n_train" "$n_test" "$((simulated - start))" "$((trained - simulated))"
