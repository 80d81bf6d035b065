#!/usr/bin/env bash
# The sequence model on real frames (issue 47): the real-sensor protocol
# (scripts/reproduce-real.sh: three contiguous folds, planar, each held fold scored by a
# network trained on the others) run twice on each SEQUENCE, with configs/real.json
# (per-frame dice, the frozen protocol) and with configs/real.json plus network.carry_over
# (the sequence model, nothing else changed), constant+ar1 scored beside both. Each held
# fold's sequence LL (the joint log-likelihood of its errors in their run; a per-frame
# method's is its LL) and the APE of Eq. 17 closed over it (the sequence model and
# constant+ar1 with their whitened residuals). Nothing is chosen here: it is reported
# whatever it shows. Writes OUT/SEQUENCE/{per-frame,sequence}/ and
# experiments/real/results/sequence-model.md.
# Usage: experiments/real/sequence-model.sh OUT SEQUENCE...   (DICE_BIN: a built dice)
set -euo pipefail
cd "$(dirname "$0")/../.."
[[ $# -ge 2 ]] || { echo "usage: experiments/real/sequence-model.sh OUT SEQUENCE..." >&2; exit 2; }
out=$1
shift
mkdir -p "$out"
python3 -c 'import json, sys; c = json.load(open("configs/real.json")); c["network"]["carry_over"] = True; json.dump(c, open(sys.argv[1], "w"))' \
    "$out/real-seq.json"
for seq in "$@"; do
    name=$(basename "$seq")
    [[ -f "$out/$name/per-frame/real.json" ]] ||
        bash scripts/reproduce-real.sh "$seq" "$out/$name/per-frame" --baseline constant+ar1 > /dev/null
    [[ -f "$out/$name/sequence/real.json" ]] ||
        bash scripts/reproduce-real.sh "$seq" "$out/$name/sequence" --config "$out/real-seq.json" --baseline constant+ar1 > /dev/null
    echo "scored $seq" >&2
done
python3 - "$out" "$@" <<'PY'
import json, statistics, sys
from pathlib import Path

out, sequences = Path(sys.argv[1]), sys.argv[2:]
lines = [
    "# The sequence model on real frames",
    "",
    "Each held fold of the real-sensor protocol (`experiments/real/sequence-model.sh`): the sequence LL (nats a",
    "sample; a per-frame method's is its LL) of the constant, constant+ar1, per-frame dice (configs/real.json) and",
    "the sequence model (configs/real.json with `network.carry_over`), and the APE of Eq. 17 closed over the fold",
    "as a ratio to the constant's (the sequence model and constant+ar1 with their whitened residuals).",
    "",
    "| sequence | fold | samples | seq LL constant | seq LL constant+ar1 | seq LL dice (per frame) | seq LL sequence model "
    "| APE dice / constant | APE sequence model / constant | APE constant+ar1 / constant |",
    "|---|---|---|---|---|---|---|---|---|---|",
]
gains, wins, ratios, per_frame_ratios = [], 0, [], []
for seq in sequences:
    name = Path(seq).name
    runs = {k: {(r["fold"], r["method"]): r for r in json.loads((out / name / k / "real.json").read_text())["rows"]}
            for k in ("per-frame", "sequence")}
    for fold in sorted({f for f, _ in runs["sequence"]}):
        c, a = runs["sequence"][(fold, "constant")], runs["sequence"][(fold, "constant+ar1")]
        d, s = runs["per-frame"][(fold, "dice")], runs["sequence"][(fold, "dice")]
        gains.append(s["sequence_ll"] - d["sequence_ll"])
        wins += s["sequence_ll"] > d["sequence_ll"]
        ratios.append(s["ape_ratio"])
        per_frame_ratios.append(d["ape_ratio"])
        lines.append(f"| {name} | {fold} ({c['held']}) | {c['n']} | {c['sequence_ll']:.3f} | {a['sequence_ll']:.3f} | "
                     f"{d['sequence_ll']:.3f} | {s['sequence_ll']:.3f} | {d['ape_ratio']:.2f} | {s['ape_ratio']:.2f} | "
                     f"{a['ape_ratio']:.2f} |")
spread = lambda v: f"{statistics.mean(v):+.3f} ± {statistics.stdev(v):.3f}" if len(v) > 1 else f"{v[0]:+.3f}"
lines += [
    "",
    f"Over the {len(gains)} folds: the sequence model's sequence LL minus per-frame dice's {spread(gains)} nats a sample "
    f"(above on {wins} of {len(gains)}); its APE ratio to the constant {statistics.mean(ratios):.2f} against per-frame "
    f"dice's {statistics.mean(per_frame_ratios):.2f} (lower on {sum(r < q for r, q in zip(ratios, per_frame_ratios))} "
    f"of {len(ratios)}).",
]
path = Path("experiments/real/results/sequence-model.md")
path.with_suffix(".tmp").write_text("\n".join(lines) + "\n")
path.with_suffix(".tmp").replace(path)
print("\n".join(lines))
PY
