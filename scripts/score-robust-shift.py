#!/usr/bin/env python3
"""The odometry's robust second estimate as a term of the covariance.

`dice simulate vo` aligns every pair twice: by least squares (the measurement z) and
again, from ξ = 0 and coarse to fine, by Tukey's biweight (dice_vo's robust_motion). An
occluder pulls the first and gets no weight in the second, so their difference
δ = z − z_robust (robust-shift.csv) estimates the error e = z − z* on the frames where
it is large, from the two frames alone. With e = δ + (e − δ) and the second part
independent of δ, E[eeᵀ | δ] = δδᵀ + Cov(e − δ): δδᵀ is added, at weight 1 (nothing is
fitted), to a covariance of the rest:

- dice+cramer-rao+shift: ½(R + c·B) + δδᵀ, the headline method plus the shift;
- cramer-rao+shift: c·B + δδᵀ, the scaled bound plus the shift (no network).

For each loop scored by scripts/score-loops.sh under SCORED, this writes both to
OUT/LOOP/ from `dice predict`'s R, the loop's cramer-rao.csv and robust-shift.csv, with
the run's factor c (RUN/cramer-rao.json), and scores them as `file:` methods with `dice
eval` and `dice trajectory`, beside the constant, `cramer-rao` and `dice+cramer-rao`. It
checks that each method minus its base is δδᵀ: rank one, its one eigenvalue |δ|².

Usage: scripts/score-robust-shift.py RUN SCORED OUT   (needs target/release/dice, numpy)
"""
import csv
import json
import sys
from pathlib import Path

import numpy as np

from file_methods import each_loop, score_loop

run_dir, scored, out = (Path(a).resolve() for a in sys.argv[1:4])


def shifts(path):
    """frame → δ, from a robust-shift.csv."""
    return {r["frame"]: np.array([float(r[f"d{k}"]) for k in range(3)]) for r in csv.DictReader(open(path))}


def adds_shift(m, base, d):
    """Whether M − base is δδᵀ: eigenvalues (0, 0, |δ|²) to 1e-9 of the base's scale."""
    lam = np.linalg.eigvalsh(m - base)
    scale = max(np.abs(base).max(), d @ d)
    return np.allclose(lam, [0.0, 0.0, d @ d], atol=1e-9 * scale)


c = json.load(open(run_dir / "cramer-rao.json"))["scale"]
for loop, dest, r, b in each_loop(run_dir, scored, out):
    delta = shifts(loop / "data/robust-shift.csv")
    bases = {"dice+cramer-rao+shift": {f: 0.5 * (r[f] + c * b[f]) for f in r},
             "cramer-rao+shift": {f: c * b[f] for f in r}}
    methods = {}
    for name, base in bases.items():
        methods[name] = {f: base[f] + np.outer(delta[f], delta[f]) for f in r}
        bad = next((f for f in r if not adds_shift(methods[name][f], base[f], delta[f])), None)
        if bad:
            sys.exit(f"score-robust-shift: {loop.name} {bad}: {name} minus its base is not δδᵀ")
    score_loop(run_dir, loop, dest, methods, "constant,cramer-rao,dice+cramer-rao")
    print(f"scored {loop.name}")
