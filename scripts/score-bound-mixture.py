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
the mixture (`dice eval` and `dice trajectory` with the method `dice+cramer-rao`, which
`dice predict --cramer-rao` writes) scored as the method `dice`, so that
scripts/tuning_table.py reads it as any variant, beside the constant. (The loops of
results/tuning-bound-mixture.md were first scored with the mixture computed here from
`dice predict`'s CSV; the method gives the same numbers, and
crates/dice-cli/tests/pipeline.rs checks it against that computation.)

The rule, written before any loop was scored: the mixture is adopted (as a product mode
that reads the bound at predict time) only if it fails the per-loop bar (mean LL below
the constant's, or loop-closed APE above 1.25 times the constant's) on fewer of the 22
tuning loops than the ensemble alone, scored on the same run; on a tie it is not.

Usage: scripts/score-bound-mixture.py RUN SCORED OUT   (needs target/release/dice)
"""
import json
import subprocess
import sys
from pathlib import Path

dice = "target/release/dice"
run_dir, scored, out = (Path(a) for a in sys.argv[1:4])


def as_dice(report):
    """The JSON report with the mixture renamed `dice` and dice's own rows dropped."""
    methods = [m for m in report["methods"] if m["method"] != "dice"]
    for m in methods:
        if m["method"] == "dice+cramer-rao":
            m["method"] = "dice"
    return {**report, "methods": methods}


def scored_json(*args):
    return as_dice(json.loads(subprocess.run([dice, *map(str, args), "--model", run_dir, "--baseline",
                                              "constant,dice+cramer-rao", "--json"],
                                             check=True, capture_output=True, text=True).stdout))


for loop in sorted(p for p in scored.iterdir() if (p / "data/labels.csv").exists()):
    dest = out / loop.name
    dest.mkdir(parents=True, exist_ok=True)
    (dest / "eval.json").write_text(json.dumps(scored_json("eval", "--data", loop / "data")))
    (dest / "trajectory.json").write_text(json.dumps(scored_json("trajectory", "--data", loop / "data/tum")))
    print(f"scored the mixture on {loop.name}")
