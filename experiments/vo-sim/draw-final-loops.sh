#!/usr/bin/env bash
# The protocol's last step, once every choice is frozen: draws three loops per scenario
# at random (seeds 10000-99999, each on a floor 100-999 that no loop already under
# WORKDIR shows), scores WORKDIR/run (and WORKDIR/run-rest where there is one) on them
# (experiments/vo-sim/score-loops.sh) into WORKDIR/final-DATE, and records in its drawn.txt when and
# at which commit they were drawn, and in experiments/vo-sim/results/final-draws/final-DATE.txt that line and
# the loops (to commit: experiments/vo-sim/reproduce-paper.sh makes the draw again in a clean clone);
# experiments/vo-sim/paper_tables.py then lists them in experiments/vo-sim/results/loops.md, and experiments/vo-sim/seed-spread.sh
# scores the other training seeds' runs on them. Run it once per freeze: a draw looked at
# and then redrawn is no longer a fresh draw.
# Usage: experiments/vo-sim/draw-final-loops.sh [WORKDIR] WHY   (WORKDIR: reproduce-paper's, default runs/paper;
#        WHY: what was frozen, for drawn.txt)
set -euo pipefail
cd "$(dirname "$0")/../.."
source experiments/vo-sim/training-sets.sh
work=runs/paper
if [[ -d "${1:-}" ]]; then work=$1; shift; fi
why=${1:?say what was frozen (for drawn.txt)}
trained "$work/run" && [[ -d "$work/test" ]] || { echo "run experiments/vo-sim/reproduce-paper.sh first ($work)" >&2; exit 1; }
cargo build --release -q --workspace  # target/release/dice, as the README's Install builds it
out=$work/final-$(date -u +%Y%m%d-%H%M)
[[ ! -e "$out" ]] || { echo "$out exists" >&2; exit 1; }
# Floors already shown, by the loops under WORKDIR (SCENARIO-SEED-FLOOR folders).
used=$(find "$work" -mindepth 2 -maxdepth 2 -type d -name '*-*-*' | sed 's/.*-//' | sort -u | tr '\n' ' ')
specs=$(python3 - "$used" <<'PY'
import random, sys
draw, used = random.SystemRandom(), set(sys.argv[1].split())
floors = [f for f in range(100, 1000) if str(f) not in used]
for scenario in ["dynamic", "white-wall", "unseen-dynamic"]:
    for _ in range(3):
        floor = floors.pop(draw.randrange(len(floors)))
        print(f"{scenario}:{draw.randrange(10000, 100000)}:{floor}")
PY
)
mkdir -p "$out"
echo "drawn at random on $(date -u +%Y-%m-%d) at commit $(git rev-parse --short HEAD), $why" > "$out/drawn.txt"
# shellcheck disable=SC2086 # the loop list is words
record_final_draw "$out" $specs  # experiments/vo-sim/results/final-draws/: commit it, so that a clean clone scores this draw too
echo "final loops: $specs" | tr '\n' ' ' >&2; echo >&2
rest=()
if trained "$work/run-rest"; then rest=(--rest "$work/run-rest"); fi
# shellcheck disable=SC2086 # the loop list is words
bash experiments/vo-sim/score-loops.sh "${rest[@]}" "$work/run" "$out" "$(loop_length "$work/test")" $specs
