#!/usr/bin/env bash
# A gate on the headline: drop the networks' half of the mixture on frames whose robust
# shift the bound cannot explain. `dice+cramer-rao+shift+gate` of `dice eval` and `dice
# trajectory` is, per frame, c·B + δδᵀ (cramer-rao+shift) where δᵀ(c·B)⁻¹δ > χ²_p(0.999)
# and ½(R + c·B) + δδᵀ (the headline, dice+cramer-rao+shift) elsewhere
# (dice_train::predictor::gate_networks_by_shift). The level is not tuned: with no
# occluder δ's covariance is a small part of the bound's, so the test fires where the
# robust pass rejected pixels; there δδᵀ carries the error and the networks, too wide on
# occluders they have not seen (the final draw final-20261220-1650's loop 52029/542,
# where every method with the networks closed at 1.69 times the constant's APE and
# cramer-rao+shift at 0.34), set only how the closure spreads it.
# Measured on 36 fresh tuning loops that no earlier choice, look or draw has seen (seeds
# 901-936, 12 per scenario, each on a floor 1301-1336 of its own), scored with
# configs/vo.json trained with seeds 0, 1 and 2 (WORKDIR/run, WORKDIR/seed-SEED/run,
# trained here where absent) into WORKDIR/gate/seed-SEED/loops; writes
# results/tuning-shift-gate.md (scripts/tuning_table.py's margins, then the rule and how
# often the gate fires per class of frames).
#
# The rule, written before any of these loops was scored: for each method and training
# seed, count the places it misses the fresh-loop bar on these loops (each loop where its
# mean LL is below the constant's or its loop-closed APE above 1.25 times the constant's,
# and each scenario whose mean APE ratio to the constant is 1 or more).
# dice+cramer-rao+shift+gate replaces dice+cramer-rao+shift as the headline if, summed
# over training seeds 0, 1 and 2, it misses in fewer places and for no single seed in
# more; on equal sums (and no seed worse), if its mean APE ratio to the constant over the
# 36 loops and three seeds is lower. Run with fewer seeds, the script decides nothing.
# Usage: scripts/tune-shift-gate.sh [WORKDIR] SEED...   (WORKDIR: reproduce-paper's, default runs/paper)
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/training-sets.sh
work=runs/paper
if [[ -d "${1:-}" ]]; then work=$1; shift; fi
[[ -f "$work/train/labels.csv" ]] && trained "$work/run" || { echo "run scripts/reproduce-paper.sh first ($work)" >&2; exit 1; }
cargo build --release -q --workspace  # target/release/dice, as the README's Install builds it
python=$(numpy_python)
mapfile -t loops < <(fresh_loops 900 1300)
rows=() dirs=()
for s in 0 "$@"; do
    scored=$(score_seed_loops "$work" "$s" "$work/gate" "${loops[@]}")
    rows+=("dice+cramer-rao+shift, training seed $s=$scored@dice+cramer-rao+shift"
           "dice+cramer-rao+shift+gate, training seed $s=$scored@dice+cramer-rao+shift+gate")
    dirs+=("$scored")
done
rows+=("cramer-rao+shift, c·B + δδᵀ (no network)=$work/gate/seed-0/loops@cramer-rao+shift")
python3 scripts/tuning_table.py results/tuning-shift-gate.md \
    "The shift gate on 36 fresh tuning loops: dice+cramer-rao+shift or dice+cramer-rao+shift+gate" "${rows[@]}" > /dev/null
"$python" scripts/shift_gate.py results/tuning-shift-gate.md "${dirs[@]}"
