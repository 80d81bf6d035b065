#!/usr/bin/env bash
# Errors that come in runs on real frames (issue 47, the baselines): the constant
# covariance beside its carry-over counterpart `constant+ar1` (e_i = A e_{i−1} + w_i, one
# A and one Q fitted on the training blocks' consecutive errors), through the real-sensor
# protocol (scripts/reproduce-real.sh, three contiguous folds, planar): each held fold's
# sequence LL (the joint log-likelihood of its errors in their run) and the APE of
# Eq. 17 closed with each (constant+ar1's with the whitened residuals). Neither reads a
# network: both are fitted on the training split before the first epoch, so the runs
# train configs/real.json for one epoch. Nothing is chosen here. Writes OUT/SEQUENCE/
# and experiments/real/results/carry-over.md.
# Usage: experiments/real/carry-over.sh OUT SEQUENCE...   (DICE_BIN: a built dice)
set -euo pipefail
cd "$(dirname "$0")/../.."
[[ $# -ge 2 ]] || { echo "usage: experiments/real/carry-over.sh OUT SEQUENCE..." >&2; exit 2; }
out=$1
shift
mkdir -p "$out"
python3 -c 'import json, sys; c = json.load(open("configs/real.json")); c["epochs"] = 1; json.dump(c, open(sys.argv[1], "w"))' "$out/one-epoch.json"
for seq in "$@"; do
    [[ -f "$out/$(basename "$seq")/real.json" ]] ||
        bash scripts/reproduce-real.sh "$seq" "$out/$(basename "$seq")" --config "$out/one-epoch.json" --baseline constant+ar1 > /dev/null
    echo "scored $seq" >&2
done
python3 - "$out" "$@" <<'PY'
import json, statistics, sys
from pathlib import Path

out, sequences = Path(sys.argv[1]), sys.argv[2:]
lines = [
    "# The carry-over baseline on real frames",
    "",
    "Errors that come in runs on real frames: the constant covariance and its carry-over counterpart",
    "`constant+ar1` (one A and one Q fitted on the training blocks), each held fold of the real-sensor",
    "protocol scored by its sequence LL (nats a sample; the constant's equals its per-frame LL) and by",
    "the APE of Eq. 17 closed over the held fold (`experiments/real/carry-over.sh`).",
    "",
    "| sequence | fold | samples | seq LL constant | seq LL constant+ar1 | LL constant+ar1 (per frame, P) | APE constant+ar1 / constant |",
    "|---|---|---|---|---|---|---|",
]
gains, ratios = [], []
for seq in sequences:
    name = Path(seq).name
    rows = json.loads((out / name / "real.json").read_text())["rows"]
    by = {(r["fold"], r["method"]): r for r in rows}
    for fold in sorted({r["fold"] for r in rows}):
        c, a = by[(fold, "constant")], by[(fold, "constant+ar1")]
        gains.append(a["sequence_ll"] - c["sequence_ll"])
        ratios.append(a["ape_ratio"])
        lines.append(f"| {name} | {fold} ({c['held']}) | {c['n']} | {c['sequence_ll']:.3f} | {a['sequence_ll']:.3f} | "
                     f"{a['ll']:.3f} | {a['ape_ratio']:.2f} |")
spread = lambda v: f"{statistics.mean(v):+.3f} ± {statistics.stdev(v):.3f}" if len(v) > 1 else f"{v[0]:+.3f}"
lines += [
    "",
    f"Over the {len(gains)} folds: constant+ar1's sequence LL minus the constant's {spread(gains)} nats a sample "
    f"(above on {sum(g > 0 for g in gains)} of {len(gains)}); its APE ratio {statistics.mean(ratios):.2f} "
    f"(below 1 on {sum(r < 1 for r in ratios)} of {len(ratios)}, worst {max(ratios):.2f}).",
]
path = Path("experiments/real/results/carry-over.md")
path.with_suffix(".tmp").write_text("\n".join(lines) + "\n")
path.with_suffix(".tmp").replace(path)
print("\n".join(lines))
PY
