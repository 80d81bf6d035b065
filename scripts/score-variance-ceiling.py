#!/usr/bin/env python3
"""dice's covariances with a ceiling: no variance larger than any squared error of training.

The networks' log-variances may range over [-30, 15] (in the errors' scale), and on
frames unlike any of training they use it: on every Unseen-Dynamic tuning loop, and on
the first crossing of Dynamic 232/13, the ensemble's summed variance over a crossing is
10⁴ to 10⁶ times the crossing's Σe² (results/tuning-bound-mixture.md's runs, seen with
`dice predict --member`), though no training error came near. In the loop closure
(Eq. 17) such a crossing takes the whole correction from the others. The ceiling caps
each component's variance at the largest squared error the training set holds in it,
cᵢ = maxₙ eₙᵢ² (TRAIN's labels.csv), by a congruence that keeps R's correlations and
its positive definiteness:

    R' = D R D,   D = diag(min(1, √(cᵢ / Rᵢᵢ))).

R' = R wherever the networks stay inside what training showed; nothing is fitted.
(The lever was designed after looking at those tuning loops; the fresh test loops
drawn at the end are what it is finally judged on.)

For each loop scored by scripts/score-loops.sh under SCORED, this writes to OUT/LOOP/
dice with the ceiling (ceiling.csv) and the mixture with the scaled bound,
½(R' + c·B) (mixture.csv, c from RUN/cramer-rao.json), and scores them as `file:`
methods with `dice eval` and `dice trajectory` (scripts/file_methods.py).

The rule, written before any loop was scored with it: the ceiling is adopted (applied
to dice's covariances at predict time) only if dice with it fails the per-loop bar
(mean LL below the constant's, or loop-closed APE above 1.25 times the constant's) on
fewer of the 22 tuning loops of training seed 0 than without it (4 loops), and on no
more of training seed 2's (5 loops). The mixture with it is judged the same way against
the mixture without it (4 and 3 loops).

Usage: scripts/score-variance-ceiling.py RUN TRAIN SCORED OUT   (needs target/release/dice, numpy)
"""
import sys
from pathlib import Path

import numpy as np

from file_methods import ceiling_and_bound_factor, each_loop, score_loop

run_dir, train, scored, out = (Path(a).resolve() for a in sys.argv[1:5])


def with_ceiling(r, cap):
    """D R D with D = diag(min(1, √(capᵢ / Rᵢᵢ)))."""
    d = np.minimum(1.0, np.sqrt(cap / np.diag(r)))
    return d[:, None] * r * d[None, :]


cap, c = ceiling_and_bound_factor(run_dir, train)
for loop, dest, r, b in each_loop(run_dir, scored, out):
    ceiling = {f: with_ceiling(r[f], cap) for f in r}
    methods = {"ceiling": ceiling, "mixture": {f: 0.5 * (ceiling[f] + c * b[f]) for f in r}}
    score_loop(run_dir, loop, dest, methods, "constant,dice+cramer-rao")
    capped = sum(bool((np.diag(r[f]) > cap).any()) for f in r)
    print(f"scored the variance ceiling on {loop.name} ({capped} of {len(r)} frames capped)")
