#!/usr/bin/env bash
# Fig. 7 for the tables: the first test loop of each scenario closed (Eq. 17) with the
# constant, the scaled Cramér–Rao bound, CELLO, dice, the old headline dice+cramer-rao+shift
# and the headline rest+cramer-rao+shift, over the ground truth and the odometry, drawn into
# the loop's fig7.png (which experiments/vo-sim/paper_tables.py copies to experiments/vo-sim/results/). The headline's
# covariances are WORKDIR/run-rest's ½(R_rest + c_rest·B) + δδᵀ, written by `dice predict`
# beside the loop's data as rest+cramer-rao+shift.csv and drawn as that `file:` method.
# Usage: experiments/vo-sim/draw-fig7.sh WORKDIR   (after experiments/vo-sim/reproduce-paper.sh scored WORKDIR/test)
set -euo pipefail
cd "$(dirname "$0")/../.."
source experiments/vo-sim/training-sets.sh
work=$1
dice=target/release/dice
trained "$work/run" && trained "$work/run-rest" || { echo "no trained $work/run and $work/run-rest: run experiments/vo-sim/reproduce-paper.sh" >&2; exit 1; }
for scenario in dynamic white-wall unseen-dynamic; do
    first=$(tr ' ' '\n' <<< "$test_loops" | grep -m1 "^$scenario:" | tr : -)
    tum=$work/test/$first/data/tum
    "$dice" predict --model "$work/run-rest" --method dice+cramer-rao+shift "$tum" -o "$tum/rest+cramer-rao+shift.csv"
    "$dice" trajectory --model "$work/run" --data "$tum" \
        --baseline "constant,cramer-rao,cello,dice+cramer-rao+shift,file:$tum/rest+cramer-rao+shift.csv" \
        --plot "$work/test/$first/fig7.png" > /dev/null
done
