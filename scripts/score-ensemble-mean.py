#!/usr/bin/env python3
"""The ensemble's members combined in their own parameters instead of by their covariances' mean.

dice's ensemble predicts the mean of its members' covariances, R = (1/M) Σ R_m, the
second moment of the mixture of their Gaussians. Where one member of five predicts a
covariance many times the others' on a frame, that mean is a fifth of it: on the
clean frames of its own training set the tables' run predicts about 25 times the
error's variance in y and yaw, where each network alone predicts about twice it. The
loop closure (Eq. 17) splits a loop's error by the covariances' contrast, and that
inflation flattens it. The network's own parameters give another mean: with each
member's R_m = L_m D_m L_mᵀ (unit lower-triangular L_m, D_m = diag(exp d_m): the
paper's LDL with exp diagonal, Eq. 11), the log-Cholesky mean averages the free parameters,
l̄ = (1/M) Σ l_m and d̄ = (1/M) Σ d_m, and R̄ = L̄ diag(exp d̄) L̄ᵀ: a geometric mean
of the members' sizes, positive definite, which a single outlying member moves by
a fifth of its log-variance rather than of its variance.

For each loop scored by scripts/score-loops.sh under SCORED, this writes to OUT/LOOP/
the log-Cholesky mean of the members (`dice predict --member M`, each with the run's
variance ceiling), log-cholesky.csv, and its mixture with the scaled bound,
½(R̄ + c·B) (log-cholesky+cramer-rao.csv), and scores them as `file:` methods with
`dice eval` and `dice trajectory`, beside the constant and `dice+cramer-rao`. As a
check it rebuilds each member's R from its LDL factors (to 1e-9 of √(R_ii R_jj)).

Usage: scripts/score-ensemble-mean.py RUN SCORED OUT   (needs target/release/dice, numpy)
"""
import json
import sys
from pathlib import Path

import numpy as np

from file_methods import each_loop, predicted, score_loop

run_dir, scored, out = (Path(a).resolve() for a in sys.argv[1:4])


def ldl(r):
    """(L, d): R = L diag(exp d) Lᵀ, L unit lower-triangular."""
    chol = np.linalg.cholesky(r)
    diag = np.diag(chol)
    return chol / diag[None, :], 2 * np.log(diag)


def log_cholesky_mean(members):
    """L̄ diag(exp d̄) L̄ᵀ with L̄ and d̄ the members' means."""
    factors = [ldl(r) for r in members]
    for r, (l, d) in zip(members, factors):
        s = np.sqrt(np.diag(r))
        if np.abs((l @ np.diag(np.exp(d)) @ l.T - r) / np.outer(s, s)).max() > 1e-9:
            sys.exit("score-ensemble-mean: an LDL factorisation does not rebuild its R")
    l = np.mean([f[0] for f in factors], axis=0)
    d = np.mean([f[1] for f in factors], axis=0)
    return l @ np.diag(np.exp(d)) @ l.T


meta = json.load(open(run_dir / "model.json"))
c = json.load(open(run_dir / "cramer-rao.json"))["scale"]
for loop, dest, r, b in each_loop(run_dir, scored, out):
    members = [predicted(run_dir, loop / "data", dest / f"member-{m}.csv", "--member", str(m))
               for m in range(1, meta["ensemble"] + 1)]
    mean = {f: log_cholesky_mean([m[f] for m in members]) for f in r}
    methods = {"log-cholesky": mean, "log-cholesky+cramer-rao": {f: 0.5 * (mean[f] + c * b[f]) for f in r}}
    score_loop(run_dir, loop, dest, methods, "constant,dice+cramer-rao")
    print(f"scored {loop.name}")
