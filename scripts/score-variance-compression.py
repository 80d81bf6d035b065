#!/usr/bin/env python3
"""dice's covariances with a soft variance ceiling: sizes above training's range compressed, not clipped.

The hard ceiling (scripts/score-variance-ceiling.py, R' = DRD with
D = diag(min(1, √(cₖ / Rₖₖ))), cₖ = maxₙ eₙₖ² of TRAIN's labels.csv) mended the loop
closures in which one crossing took the whole correction, but on Unseen-Dynamic, where
every crossing lies above the ceiling, it made all crossings the same size and lost how
the networks rank them: the mean APE ratio to the constant rose from 0.50 to 0.82 on 24
fresh tuning loops (results/tuning-ceiling-fresh.md). Here each variance above cₖ is
compressed by an increasing map f, so the ranking is kept and an absurd size comes down,
by the same congruence R' = DRD (correlations kept, positive definite) with
Dₖ = √(f(Rₖₖ) / Rₖₖ) above the ceiling and 1 below it:

    log:    f(v) = c (1 + ln(v / c))   (continuous with slope 1 at v = c; no parameter)
    sqrt:   f(v) = c (v / c)^½          (continuous at v = c)

Nothing is fitted. For each loop scored by scripts/score-loops.sh under SCORED this
writes to OUT/LOOP/ dice with each map (log.csv, sqrt.csv) and the mixture with the
scaled bound on each, ½(R' + c·B) (log-mixture.csv, sqrt-mixture.csv, c from
RUN/cramer-rao.json), and scores them as `file:` methods (scripts/file_methods.py).

The rule, written and committed before any loop was scored with it: over the three
sets of tuning loops (training seed 0's 22 and its 24 fresh ones, seeds 401-424, and
training seed 2's 22), a map is adopted for dice only if dice with it fails the
per-loop bar (mean LL below the constant's, or loop-closed APE above 1.25 times the
constant's) on fewer loops in all than without it (4 + 2 + 5 = 11), on no more in any
one set, and raises no scenario's mean APE ratio to the constant in any set by more
than 0.05; if both maps pass, the one failing fewer loops, and on a tie `log`, which
has no parameter. The mixture with a map is judged the same way against the mixture
without (4 + 1 + 3 = 8).

Usage: scripts/score-variance-compression.py RUN TRAIN SCORED OUT   (needs target/release/dice, numpy)
"""
import sys
from pathlib import Path

import numpy as np

from file_methods import ceiling_and_bound_factor, each_loop, score_loop

run_dir, train, scored, out = (Path(a).resolve() for a in sys.argv[1:5])

MAPS = {"log": lambda v, c: c * (1.0 + np.log(v / c)), "sqrt": lambda v, c: c * np.sqrt(v / c)}


def compressed(r, cap, f):
    """D R D with Dₖ = √(f(Rₖₖ) / Rₖₖ) where Rₖₖ > capₖ, else 1."""
    v = np.diag(r)
    d = np.where(v > cap, np.sqrt(f(np.maximum(v, cap), cap) / v), 1.0)
    return d[:, None] * r * d[None, :]


cap, c = ceiling_and_bound_factor(run_dir, train)
for loop, dest, r, b in each_loop(run_dir, scored, out):
    methods = {}
    for name, f in MAPS.items():
        methods[name] = {k: compressed(r[k], cap, f) for k in r}
        methods[f"{name}-mixture"] = {k: 0.5 * (methods[name][k] + c * b[k]) for k in r}
    score_loop(run_dir, loop, dest, methods, "constant,dice+cramer-rao")
    above = sum(bool((np.diag(r[k]) > cap).any()) for k in r)
    print(f"scored the compressed variances on {loop.name} ({above} of {len(r)} frames above the ceiling)")
