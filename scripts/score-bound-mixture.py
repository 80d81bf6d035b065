#!/usr/bin/env python3
"""dice's ensemble with the alignment's scaled Cramér–Rao bound as one more member.

The ensemble's covariance is the mean of its members' (the moment-matched mixture of
their Gaussians, docs/guide.md). This adds the scaled bound c·σ̂²(JᵀJ)⁻¹ (c the factor
`dice train` fitted on the training split, RUN/cramer-rao.json) as a second member
beside the whole ensemble, with equal weight and nothing else fitted:

    R_mix = ½ (R_dice + c·σ̂²(JᵀJ)⁻¹).

R_mix ⪰ ½ R_dice and ⪰ ½ c·σ̂²(JᵀJ)⁻¹, so on a frame where either is cautious the
mixture cannot be more than twice as confident as it: the network's over-confidence on
people it has not seen is bounded by the bound's, which sees the pair as the odometry
aligned it; and the bound ranks unseen crossings better than any network
(results/ranking-diagnosis.md).

For each loop scored by scripts/score-loops.sh under SCORED, this writes OUT/LOOP/ with
the mixture scored as the method `dice` (so scripts/tuning_table.py reads it as any
variant) beside the constant: `dice predict` on the loop, the mixture written as a
covariance CSV (data/dice-bound.csv and its TUM twin), then `dice eval` and `dice
trajectory` with it as a `file:` baseline.

The rule, written before any loop was scored: the mixture is adopted (as a product mode
that reads the bound at predict time) only if it fails the per-loop bar (mean LL below
the constant's, or loop-closed APE above 1.25 times the constant's) on fewer of the 22
tuning loops than the ensemble alone, scored on the same run; on a tie it is not.

Usage: scripts/score-bound-mixture.py RUN SCORED OUT   (needs target/release/dice)
"""
import csv
import json
import subprocess
import sys
from pathlib import Path

dice = "target/release/dice"
run_dir, scored, out = (Path(a) for a in sys.argv[1:4])
scale = json.load(open(run_dir / "cramer-rao.json"))["scale"]
COV = ["cov_0_0", "cov_0_1", "cov_0_2", "cov_1_1", "cov_1_2", "cov_2_2"]


def covariances(path):
    return {r["frame"]: [float(r[k]) for k in COV] for r in csv.DictReader(open(path))}


def write_mixture(predicted, bound, path, rename=lambda f: f):
    with open(path, "w") as f:
        f.write("frame," + ",".join(COV) + "\n")
        for frame, b in bound.items():
            r = predicted[frame]
            f.write(rename(frame) + "," + ",".join(f"{(x + scale * y) / 2:e}" for x, y in zip(r, b)) + "\n")


def as_dice(report, name):
    """The JSON report with method `name` renamed `dice` and dice's own rows dropped."""
    methods = [m for m in report["methods"] if not m["method"].startswith("dice")]
    for m in methods:
        if m["method"] == name:
            m["method"] = "dice"
    return {**report, "methods": methods}


def json_of(*args):
    return json.loads(subprocess.run([dice, *map(str, args)], check=True, capture_output=True, text=True).stdout)


for loop in sorted(p for p in scored.iterdir() if (p / "data/labels.csv").exists()):
    data, dest = loop / "data", out / loop.name
    dest.mkdir(parents=True, exist_ok=True)
    subprocess.run([dice, "predict", "--model", run_dir, data / "labels.csv", "-o", dest / "dice.csv"],
                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    predicted, bound = covariances(dest / "dice.csv"), covariances(data / "cramer-rao.csv")
    mix, mix_tum = dest / "dice-bound.csv", dest / "dice-bound-tum.csv"
    write_mixture(predicted, bound, mix)
    write_mixture(predicted, bound, mix_tum, lambda f: f.replace("frames/", "rgb/"))
    ev = json_of("eval", "--model", run_dir, "--data", data, "--baseline", f"constant,file:{mix}", "--json")
    tr = json_of("trajectory", "--model", run_dir, "--data", data / "tum", "--baseline", f"constant,file:{mix_tum}",
                 "--json")
    (dest / "eval.json").write_text(json.dumps(as_dice(ev, f"file:{mix}")))
    (dest / "trajectory.json").write_text(json.dumps(as_dice(tr, f"file:{mix_tum}")))
    print(f"scored the mixture on {loop.name}")
