#!/usr/bin/env python3
"""The scaled Cramér–Rao bound as a floor under dice's covariance, instead of a member.

`dice+cramer-rao` is the mixture ½(R + c·B): it can never be more than twice as
confident as the scaled bound c·B, but it also halves R where the networks predict a
crossing far larger than the bound, which flattens the contrast between crossings and
clean floor that the loop closure (Eq. 17) splits a loop's error by. Two ways to keep
the protection and more of the contrast:

- floor: the smallest common upper bound of R and c·B in the Loewner order along
  their shared axes. With R = LLᵀ and L⁻¹(c·B)L⁻ᵀ = VΛVᵀ,
  max(R, c·B) = L V max(Λ, I) Vᵀ Lᵀ: R where it is the larger, c·B where R is more
  confident than the bound (never more confident than c·B; equal to R on crossings
  predicted above the bound);
- quarter: ¾R + ¼c·B, the mixture with the bound at a quarter of the weight.

For each loop scored by scripts/score-loops.sh under SCORED, this writes both to
OUT/LOOP/ (floor.csv, quarter.csv) from `dice predict`'s R and the loop's
cramer-rao.csv, with the run's factor c (RUN/cramer-rao.json), and scores them as
`file:` methods with `dice eval` and `dice trajectory`, beside the constant,
`cramer-rao` and `dice+cramer-rao`. It checks the floor is above both R and c·B
(smallest eigenvalue of the difference ≥ −1e-9 of its scale) and equals R, to 1e-9
of √(R_ii R_jj), where c·B ≤ R.

Usage: scripts/score-bound-floor.py RUN SCORED OUT   (needs target/release/dice, numpy)
"""
import json
import sys
from pathlib import Path

import numpy as np

from file_methods import each_loop, score_loop

run_dir, scored, out = (Path(a).resolve() for a in sys.argv[1:4])


def loewner_max(r, b):
    """L V max(Λ, I) Vᵀ Lᵀ, with R = LLᵀ and L⁻¹BL⁻ᵀ = VΛVᵀ."""
    chol = np.linalg.cholesky(r)
    inv = np.linalg.inv(chol)
    lam, v = np.linalg.eigh(inv @ b @ inv.T)
    m = chol @ v @ np.diag(np.maximum(lam, 1.0)) @ v.T @ chol.T
    return 0.5 * (m + m.T)


def above(m, r):
    """Whether M − R is positive semi-definite, to 1e-9 of M's scale."""
    d = np.sqrt(np.diag(m))
    return np.linalg.eigvalsh((m - r) / np.outer(d, d)).min() >= -1e-9


c = json.load(open(run_dir / "cramer-rao.json"))["scale"]
for loop, dest, r, b in each_loop(run_dir, scored, out):
    floor = {f: loewner_max(r[f], c * b[f]) for f in r}
    for f in r:
        if not (above(floor[f], r[f]) and above(floor[f], c * b[f])):
            sys.exit(f"score-bound-floor: {loop.name} {f}: the floor is not above both")
        d = np.sqrt(np.diag(r[f]))
        if above(r[f], c * b[f]) and np.abs((floor[f] - r[f]) / np.outer(d, d)).max() > 1e-9:
            sys.exit(f"score-bound-floor: {loop.name} {f}: the floor moved an R already above the bound")
    methods = {"floor": floor, "quarter": {f: 0.75 * r[f] + 0.25 * c * b[f] for f in r}}
    score_loop(run_dir, loop, dest, methods, "constant,cramer-rao,dice+cramer-rao")
    print(f"scored {loop.name}")
