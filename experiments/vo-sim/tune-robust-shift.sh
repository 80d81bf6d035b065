#!/usr/bin/env bash
# The lever for the loop closure on unseen floors: the odometry's robust second estimate.
# `dice simulate vo` writes, per frame, δ = z − z_robust (robust-shift.csv), how far the
# pixels that Tukey's biweight rejects (an occluder's) pulled the least-squares motion;
# the method `dice+cramer-rao+shift` of `dice eval` and `dice trajectory` adds δδᵀ to the
# headline, ½(R + c·B) + δδᵀ, and `cramer-rao+shift` to the scaled bound, c·B + δδᵀ (no
# network; reported, not a candidate); experiments/vo-sim/score-loops.sh scores both on every loop.
# With e = δ + (e − δ) and the second part independent of δ, E[eeᵀ | δ] = δδᵀ + Cov(e − δ):
# δδᵀ is added at weight 1, nothing is fitted. Measured on 36 fresh tuning loops that no
# earlier choice or look has seen (seeds 851-886, 12 per scenario, each on a floor
# 1251-1286 of its own: no training set, tuning, headline or odds loop and no final draw,
# floors 100-999, shows them), scored with configs/vo.json trained with seed 0 (reproduce-paper's run) and with each
# SEED (WORKDIR/seed-SEED/run, trained here where absent), into
# WORKDIR/shift/seed-SEED/loops; writes experiments/vo-sim/results/tuning-robust-shift.md (the
# margins over the constant, experiments/vo-sim/tuning_table.py, then the rule) and
# experiments/vo-sim/results/robust-shift-odds.md (the odds of a final draw, experiments/vo-sim/draw-odds.py) and
# experiments/vo-sim/results/robust-shift-explained.md (how much of the error δ explains, per class;
# experiments/vo-sim/diagnose-robust-shift.py).
#
# The rule, written before any of these loops was scored: for each method and training
# seed, count the places it misses the fresh-loop bar on these loops (each loop where its
# mean LL is below the constant's or its loop-closed APE above 1.25 times the constant's,
# and each scenario whose mean APE ratio to the constant is 1 or more).
# dice+cramer-rao+shift replaces dice+cramer-rao as the headline only if, summed over
# training seeds 0, 1 and 2, it misses in fewer places, and for no single training seed
# in more. Run with fewer seeds, the script reports the counts and decides nothing.
# Usage: experiments/vo-sim/tune-robust-shift.sh [WORKDIR] SEED...   (WORKDIR: reproduce-paper's, default runs/paper)
set -euo pipefail
cd "$(dirname "$0")/../.."
source experiments/vo-sim/training-sets.sh
work=runs/paper
if [[ -d "${1:-}" ]]; then work=$1; shift; fi
[[ -f "$work/train/labels.csv" ]] && trained "$work/run" || { echo "run experiments/vo-sim/reproduce-paper.sh first ($work)" >&2; exit 1; }
cargo build --release -q --workspace  # target/release/dice, as the README's Install builds it
python=$(numpy_python)
mapfile -t loops < <(fresh_loops 850 1250)
rows=() dirs=()
for s in 0 "$@"; do
    scored=$(score_seed_loops "$work" "$s" "$work/shift" "${loops[@]}")
    rows+=("dice+cramer-rao, training seed $s=$scored@dice+cramer-rao"
           "dice+cramer-rao+shift, ½(R + c·B) + δδᵀ, training seed $s=$scored@dice+cramer-rao+shift")
    dirs+=("$scored")
done
rows+=("cramer-rao+shift, c·B + δδᵀ (no network)=$work/shift/seed-0/loops@cramer-rao+shift")
python3 experiments/vo-sim/tuning_table.py experiments/vo-sim/results/tuning-robust-shift.md \
    "The robust shift on 36 fresh tuning loops: dice+cramer-rao or dice+cramer-rao+shift" "${rows[@]}" > /dev/null
python3 - experiments/vo-sim/results/tuning-robust-shift.md "${dirs[@]}" <<'PY'
import sys
from pathlib import Path
sys.path.insert(0, "scripts")
from tuning_table import places_missed

out, dirs = Path(sys.argv[1]), sys.argv[2:]
base, lever = "dice+cramer-rao", "dice+cramer-rao+shift"
lines = ["", "Places each method misses the bar (failing loops plus scenarios whose mean APE ratio is 1 or more):", "",
         "| training seed | dice+cramer-rao | dice+cramer-rao+shift |", "|---|---|---|"]
total, worse_somewhere, seeds = [0, 0], False, []
for d in dirs:
    n = [places_missed(d, base), places_missed(d, lever)]
    seed = d.rsplit("seed-", 1)[1].split("/")[0]
    seeds.append(seed)
    lines.append(f"| {seed} | {n[0]} | {n[1]} |")
    total = [total[0] + n[0], total[1] + n[1]]
    worse_somewhere |= n[1] > n[0]
lines.append(f"| all | {total[0]} | {total[1]} |")
if sorted(seeds) != ["0", "1", "2"]:
    verdict = f"training seeds {', '.join(seeds)} only: the rule needs 0, 1 and 2, so nothing is decided."
elif total[1] < total[0] and not worse_somewhere:
    verdict = "dice+cramer-rao+shift replaces dice+cramer-rao as the headline method."
else:
    verdict = "dice+cramer-rao stays the headline method."
lines += ["", "By the rule (experiments/vo-sim/tune-robust-shift.sh): " + verdict]
out.write_text(out.read_text() + "\n".join(lines) + "\n")
print(out.read_text())
PY
python3 experiments/vo-sim/draw-odds.py experiments/vo-sim/results/robust-shift-odds.md \
    "The odds of a final draw with the robust shift, on 36 fresh tuning loops" "${rows[@]}" > /dev/null
"$python" experiments/vo-sim/diagnose-robust-shift.py experiments/vo-sim/results/robust-shift-explained.md "$work/shift/seed-0/loops" > /dev/null
