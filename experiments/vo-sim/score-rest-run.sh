#!/usr/bin/env bash
# Adds the method rest+cramer-rao+shift to loops experiments/vo-sim/score-loops.sh scored: REST, a
# run trained on e − δ (`"target": "error_less_shift"`, configs/vo-rest.json), is scored on
# each loop's data by `dice eval` and `dice trajectory` (its dice+cramer-rao+shift,
# ½(R_rest + c_rest·B) + δδᵀ), and that row joins the loop's eval.json and trajectory.json
# as rest+cramer-rao+shift (replacing an earlier one), after checking that the constant,
# fitted on e by both runs from the same training split, scores the same in both reports.
# Usage: experiments/vo-sim/score-rest-run.sh REST LOOP_DIR...
set -euo pipefail
cd "$(dirname "$0")/../.."
rest=$1
shift
dice=target/release/dice
for dir in "$@"; do
    "$dice" eval --model "$rest" --data "$dir/data" --baseline constant,dice+cramer-rao+shift --json > "$dir/rest-eval.json"
    "$dice" trajectory --model "$rest" --data "$dir/data/tum" --baseline constant,dice+cramer-rao+shift \
        --json > "$dir/rest-trajectory.json"
    python3 - "$dir" <<'PY'
import json, os, sys
from pathlib import Path
d = Path(sys.argv[1])
NAME = "rest+cramer-rao+shift"
for report, key in (("eval", "ll"), ("trajectory", "ape_mean")):
    main, rest = (json.load(open(d / f"{p}{report}.json")) for p in ("", "rest-"))
    row = lambda r, m: next(x for x in r["methods"] if x["method"] == m)
    a, b = row(main, "constant")[key], row(rest, "constant")[key]
    if abs(a - b) > 1e-9 * abs(a):
        sys.exit(f"{d}: the constant's {key} is {a} in {report}.json and {b} in rest-{report}.json: "
                 "the two runs were not trained on the same training set")
    main["methods"] = [m for m in main["methods"] if m["method"] != NAME] + [{**row(rest, "dice+cramer-rao+shift"), "method": NAME}]
    tmp = d / f"{report}.json.tmp"
    tmp.write_text(json.dumps(main, indent=2) + "\n")
    os.replace(tmp, d / f"{report}.json")
    (d / f"rest-{report}.json").unlink()
PY
done
