#!/usr/bin/env python3
"""The Cramér–Rao bound with one factor per component instead of the paper's one factor.

The paper scales the alignment's bound B = σ̂²(JᵀJ)⁻¹ by one empirical factor c
(`dice train` fits it on the training split, RUN/cramer-rao.json). One factor keeps
B's shape: if the odometry's x, y and yaw are not equally over-confident, the ratio of
yaw to translation in c·B is wrong on every frame, and a loop closure (Eq. 17) moves
the wrong component. This fits a diagonal S = diag(s) instead, the bound becoming
S^½ B S^½, by maximum likelihood on the training set (TRAIN: its labels.csv and
cramer-rao.csv). With u = s^-½ and M = Σₙ Bₙ⁻¹ ∘ eₙeₙᵀ (∘ the entrywise product), the
NLL up to a constant is −N Σᵢ log uᵢ + ½ uᵀMu, convex in u > 0, whose minimum solves
N/uᵢ = (Mu)ᵢ (Newton's method on log u below). Only S's shape is taken from that fit:
S = c · S*/c*, with c* = (1/Np) Σ eᵀB⁻¹e the one factor fitted on the same frames, so
that the overall size stays the run's c (fitted on its training split, without the
validation frames the whole training set holds).

For each loop scored by scripts/score-loops.sh under SCORED, this writes to OUT/LOOP/
the bound with S (bound.csv) and the mixture ½(R + S^½BS^½) with dice's ensemble R
(mixture.csv, from `dice predict`), and scores them as `file:` methods with `dice
eval` and `dice trajectory`, beside the constant and the `dice+cramer-rao` method.
As a check of the computation it also scores the mixture with the one factor c
computed here (mixture-one-factor.csv), which must equal `dice+cramer-rao`.

The rule, written before any loop was scored with it: the per-component factor
replaces the single factor in `dice+cramer-rao` only if, with it, the mixture fails
the per-loop bar (mean LL below the constant's, or loop-closed APE above 1.25 times
the constant's) on fewer of the 22 tuning loops of reproduce-paper's run (training
seed 0) than with the single factor (4 loops), and on no more of training seed 2's
(3 loops). The bound alone with S is reported beside, not judged; the `cramer-rao`
baseline keeps the paper's single factor either way.

Usage: scripts/score-bound-factors.py RUN TRAIN SCORED OUT   (needs target/release/dice, numpy)
"""
import json
import sys
from pathlib import Path

import numpy as np

from file_methods import each_loop, read_covariances, score_loop, labelled_errors

run_dir, train, scored, out = (Path(a).resolve() for a in sys.argv[1:5])


def component_factors():
    """S = c·S*/c*: the shape of the per-component ML factor, the size of the run's c."""
    bounds = read_covariances(train / "cramer-rao.csv")
    e, rows = labelled_errors(train)
    b_inv = np.linalg.inv(np.array([bounds[r["frame"]] for r in rows]))
    n, p = e.shape
    one = np.einsum("ni,nij,nj->", e, b_inv, e) / (n * p)
    m = np.einsum("nij,ni,nj->ij", b_inv, e, e)
    v = np.full(p, -0.5 * np.log(one))  # v = log u, started at the single factor
    for _ in range(100):
        u = np.exp(v)
        grad = -n + u * (m @ u)
        hess = np.outer(u, u) * m + np.diag(u * (m @ u))
        step = np.linalg.solve(hess, grad)
        v -= step
        if np.abs(step).max() < 1e-12:
            break
    else:
        sys.exit("score-bound-factors: Newton's method did not converge")
    c = json.load(open(run_dir / "cramer-rao.json"))["scale"]
    return c * np.exp(-2 * v) / one, c


s, c = component_factors()
root = np.sqrt(s)
print(f"per-component factors {s} (the single factor {c:.6g}: ratios {s / c})")
for loop, dest, r, b in each_loop(run_dir, scored, out):
    bound = {f: root[:, None] * b[f] * root[None, :] for f in r}
    methods = {"bound": bound, "mixture": {f: 0.5 * (r[f] + bound[f]) for f in r},
               "mixture-one-factor": {f: 0.5 * (r[f] + c * b[f]) for f in r}}
    ev, tr = score_loop(run_dir, loop, dest, methods, "constant,cramer-rao,dice+cramer-rao")
    for report, key in ((ev, "ll"), (tr, "ape_mean")):
        by = {m["method"]: m for m in report["methods"]}
        mine, theirs = by["file:mixture-one-factor.csv"][key], by["dice+cramer-rao"][key]
        if abs(mine - theirs) > 1e-6 * max(1.0, abs(theirs)):
            sys.exit(f"score-bound-factors: {loop.name}: the one-factor mixture computed here gives {key} {mine}, "
                     f"dice+cramer-rao {theirs}")
    print(f"scored the per-component bound on {loop.name}")
