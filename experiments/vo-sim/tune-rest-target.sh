#!/usr/bin/env bash
# The networks trained on the rest of the error, e − δ, instead of e. The +shift methods
# model E[eeᵀ | δ] = δδᵀ + Cov(e − δ), but the headline puts ½(R + c·B), a covariance
# of the whole error e, in the second term's place: on an occluded frame the occluder's
# error is counted twice, in δδᵀ and in the networks' R, and R (too wide there, NEES 0.52
# on the occluded frames of the final draw's loop 52029/542) sets how the loop closure
# spreads the correction. Trained on e − δ (experiments/vo-sim/rest_target.py set: reproduce-paper's
# training set with its labels less each frame's robust shift), configs/vo.json's networks
# learn that second term, R_rest, and the Cramér–Rao factor of the rest, c_rest, is fitted
# on the same set. Candidate: `rest+cramer-rao+shift`, ½(R_rest + c_rest·B) + δδᵀ; reported
# beside it, not a candidate: `rest+shift`, R_rest + δδᵀ. Both are scored as file: methods
# (experiments/vo-sim/rest_target.py score) beside the headline on the 36 tuning loops of
# the shift gate's tuning (a lever not kept, its driver since deleted: seeds 901-936 on floors 1301-1336; no test loop or final
# draw), with configs/vo.json trained on e − δ with seeds 0, 1 and 2 (WORKDIR/rest/seed-SEED/run,
# trained here where absent), into WORKDIR/rest/seed-SEED/loops; writes
# experiments/vo-sim/results/tuning-rest-target.md (experiments/vo-sim/tuning_table.py's margins, then the rule).
#
# The rule, written before any network trained on e − δ was scored on a loop: with the
# places a method misses the fresh-loop bar counted as in the shift gate's tuning,
# rest+cramer-rao+shift replaces dice+cramer-rao+shift as the headline if, summed over
# training seeds 0, 1 and 2, it misses in fewer places and for no single seed in more; on
# equal sums (and no seed worse), if its mean APE ratio to the constant over the 36 loops
# and three seeds is lower (tuning_table.rule_lines). Run with fewer seeds, the script
# reports the counts and decides nothing.
# Usage: experiments/vo-sim/tune-rest-target.sh [WORKDIR] SEED...   (WORKDIR: reproduce-paper's, default runs/paper)
set -euo pipefail
cd "$(dirname "$0")/../.."
source experiments/vo-sim/training-sets.sh
work=runs/paper
if [[ -d "${1:-}" ]]; then work=$1; shift; fi
[[ -f "$work/train/labels.csv" ]] && trained "$work/run" || { echo "run experiments/vo-sim/reproduce-paper.sh first ($work)" >&2; exit 1; }
cargo build --release -q --workspace  # target/release/dice, as the README's Install builds it
python=$(numpy_python)
[[ -f "$work/train-rest/rest-factor.json" ]] || "$python" experiments/vo-sim/rest_target.py set "$work/train" "$work/train-rest"
mapfile -t loops < <(fresh_loops 900 1300)
rows=() dirs=()
for s in 0 "$@"; do
    gate=$(score_seed_loops "$work" "$s" "$work/gate" "${loops[@]}")
    rest=$work/rest/seed-$s/run
    trained "$rest" || target/release/dice train --config configs/vo.json --data "$work/train-rest" --out "$rest" --seed "$s"
    scored=$work/rest/seed-$s/loops
    [[ $(find "$scored" -name trajectory.json 2>/dev/null | wc -l) == "${#loops[@]}" ]] ||
        "$python" experiments/vo-sim/rest_target.py score "$rest" "$(seed_run "$work" "$s")" "$gate" "$scored"
    rows+=("dice+cramer-rao+shift, training seed $s=$scored@dice+cramer-rao+shift"
           "rest+cramer-rao+shift, ½(R_rest + c_rest·B) + δδᵀ, training seed $s=$scored@file:rest+cramer-rao+shift.csv"
           "rest+shift, R_rest + δδᵀ (not a candidate), training seed $s=$scored@file:rest+shift.csv")
    dirs+=("$scored")
done
python3 experiments/vo-sim/tuning_table.py experiments/vo-sim/results/tuning-rest-target.md \
    "The networks trained on e − δ, on the 36 tuning loops of tune-shift-gate.sh" "${rows[@]}" > /dev/null
python3 - experiments/vo-sim/results/tuning-rest-target.md "${dirs[@]}" <<'PY'
import sys
from pathlib import Path
sys.path.insert(0, "scripts")
from tuning_table import rule_lines
out = Path(sys.argv[1])
lines = rule_lines(sys.argv[2:], "dice+cramer-rao+shift", "file:rest+cramer-rao+shift.csv", "experiments/vo-sim/tune-rest-target.sh")
out.write_text(out.read_text() + "\n".join(lines) + "\n")
print(out.read_text())
PY
