#!/usr/bin/env python3
"""How large a run's covariances are on each crossing of the scored loops, against its errors.

For each stretch of a loop (consecutive frames of one class other than clean, 5 or
more), the log₁₀ of Σᵢ R_kk,i / Σᵢ e_k,i² over its frames i, per component k: 0 where
the summed variance matches the errors' second moment, +4 where it is 10⁴ times it.
Eq. 17's loop closure spreads a loop's accumulated error over its frames in proportion
to their covariances, so a crossing given far more than its share takes the correction
from the others. Given for the ensemble (x, y, yaw) and for each of its networks alone
(yaw; `dice predict --member`).

Usage: experiments/vo-sim/diagnose-crossings.py RUN SCORED OUT   (SCORED: loops experiments/vo-sim/score-loops.sh
scored; OUT: the markdown written; needs target/release/dice, numpy)
"""
import itertools
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from file_methods import labelled_errors, loops, predicted

run, scored, out = Path(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3])
meta = json.load(open(run / "model.json"))
members = meta.get("ensemble", 1)


lines = [f"# Covariance against error on each crossing of {scored}", "", __doc__.split("\n\n")[1].replace("\n", " "), "",
         f"Run: {run} (ensemble of {members}; variance ceiling: {meta.get('variance_ceiling') or 'none'}).", "",
         "| loop | stretch (first frame, frames) | ensemble x / y / yaw | yaw, each network |", "|---|---|---|---|"]
with tempfile.TemporaryDirectory() as tmp:
    for loop in loops(scored):
        e, rows = labelled_errors(loop / "data")
        classes = [r["class"] for r in rows]
        by = [predicted(run, loop / "data", Path(tmp) / f"{loop.name}-{m}.csv", *(["--member", str(m)] if m else []))
              for m in [None, *range(1, members + 1)]]
        variances = [np.array([np.diag(c[r["frame"]]) for r in rows]) for c in by]
        for cls, group in itertools.groupby(range(len(rows)), key=lambda i: classes[i]):
            frames = list(group)
            if cls == "clean" or len(frames) < 5:
                continue
            second = (e[frames] ** 2).sum(axis=0)
            ratio = [np.log10(v[frames].sum(axis=0) / second) for v in variances]
            lines.append(f"| {loop.name} | {cls} {frames[0]}, {len(frames)} | "
                         + " / ".join(f"{x:+.1f}" for x in ratio[0]) + " | "
                         + " ".join(f"{r[2]:+.1f}" for r in ratio[1:]) + " |")
        print(f"diagnosed {loop.name}")
out.write_text("\n".join(lines) + "\n")
