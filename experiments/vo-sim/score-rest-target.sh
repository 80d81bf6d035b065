#!/usr/bin/env bash
# The networks trained on e − δ (experiments/vo-sim/tune-rest-target.sh) on the test loops and on each
# final draw of WORKDIR, for each training seed whose rest run and main run were both scored
# there: rest+cramer-rao+shift and rest+shift as file: methods beside the headline
# (experiments/vo-sim/rest_target.py score), into WORKDIR/rest/seed-SEED/GROUP, and the bar per
# seed, group, method and scenario in experiments/vo-sim/results/rest-target-loops.md. No choice is made on
# these loops.
# Usage: experiments/vo-sim/score-rest-target.sh [WORKDIR]   (WORKDIR: reproduce-paper's, default runs/paper)
set -euo pipefail
cd "$(dirname "$0")/../.."
source experiments/vo-sim/training-sets.sh
work=${1:-runs/paper}
python=$(numpy_python)
for rest in "$work"/rest/seed-[0-9]*/run; do
    trained "$rest" || continue  # trained, not in training
    s=${rest%/run}; s=${s##*seed-}
    base=$work; [[ $s == 0 ]] || base=$work/seed-$s
    for group in "$work/test" "$work"/final*; do
        scored=$base/${group##*/}
        out=$work/rest/seed-$s/${group##*/}
        [[ -d "$scored" ]] || continue
        [[ $(find "$out" -name trajectory.json 2>/dev/null | wc -l) == $(loop_specs "$group" | wc -l) ]] ||
            "$python" experiments/vo-sim/rest_target.py score "$rest" "$(seed_run "$work" "$s")" "$scored" "$out"
    done
done
python3 - "$work" <<'PY'
import sys
from pathlib import Path
sys.path.insert(0, "scripts")
from tuning_table import SCENARIOS, bar_cells
work = Path(sys.argv[1])
methods = ["dice+cramer-rao+shift", "file:rest+cramer-rao+shift.csv", "file:rest+shift.csv"]
lines = ["# The networks trained on e − δ on the test loops and the final draws", "",
         "Produced by `experiments/vo-sim/score-rest-target.sh` (no choice is made on these loops). Per training seed, group of "
         "loops, method and scenario: the loops failing the bar (the method's mean LL below the constant's, or its "
         "APE above 1.25 times the constant's), the mean APE ratio to the constant, and the smallest margin of the "
         "method's mean LL over the constant's.", "",
         "| training seed | loops | method | " + " | ".join(SCENARIOS) + " |", "|---" * (len(SCENARIOS) + 3) + "|"]
for seed_dir in sorted(work.glob("rest/seed-[0-9]*"), key=lambda d: int(d.name[5:])):
    for group in [seed_dir / "test", *sorted(seed_dir.glob("final*"))]:
        if not group.is_dir():
            continue
        for m in methods:
            name = m.removeprefix("file:").removesuffix(".csv")
            lines.append(f"| {seed_dir.name[5:]} | {group.name} | {name} | " + " | ".join(bar_cells(group, m)) + " |")
Path("experiments/vo-sim/results/rest-target-loops.md").write_text("\n".join(lines) + "\n")
print("\n".join(lines))
PY
