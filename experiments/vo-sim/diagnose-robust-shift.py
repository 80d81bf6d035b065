#!/usr/bin/env python3
"""How much of the odometry's error the robust shift δ = z − z_robust explains, per
scenario and class of frame, on loops scored by experiments/vo-sim/score-loops.sh (no choice is
made on it).

Per group: the frames, the RMS of the error e per component, the RMS of e − δ (the
error the robust estimate itself would make), and the share of Σe² that δ removes,
1 − Σ|e − δ|²/Σ|e|², each component in units of the clean frames' RMS error so that
millimetres and milliradians weigh alike.

Usage: experiments/vo-sim/diagnose-robust-shift.py OUT SCORED   (needs numpy)
"""
import csv
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from file_methods import labelled_errors, loops  # noqa: E402

out, scored = Path(sys.argv[1]), Path(sys.argv[2])
groups = {}
for loop in loops(scored):
    e, rows = labelled_errors(loop / "data")
    d = np.array([[float(r[f"d{k}"]) for k in range(3)] for r in csv.DictReader(open(loop / "data/robust-shift.csv"))])
    if len(d) != len(e):
        sys.exit(f"diagnose-robust-shift: {loop}: robust-shift.csv and labels.csv differ in length")
    scenario = loop.name.rsplit("-", 2)[0]
    for i, r in enumerate(rows):
        g = groups.setdefault((scenario, r["class"]), ([], []))
        g[0].append(e[i])
        g[1].append(d[i])
clean = np.concatenate([np.array(g[0]) for (s, c), g in groups.items() if c == "clean"])
unit = np.sqrt((clean ** 2).mean(axis=0))
rms = lambda x: np.sqrt((x ** 2).mean(axis=0))
mm = lambda v: f"{v[0] * 1e3:.3f} mm, {v[1] * 1e3:.3f} mm, {v[2] * 1e3:.3f} mrad"
lines = [f"# How much of the error the robust shift explains, on {scored}", "",
         f"Produced by `experiments/vo-sim/diagnose-robust-shift.py` on the {len(loops(scored))} loops scored under {scored} "
         "(no choice is made on it). Per scenario and class: the RMS error e per component, the RMS of e − δ "
         "(what the robust estimate itself gets wrong), and the share of Σe² that δ removes, each component in "
         "units of the clean frames' RMS error.", "",
         "| scenario | class | frames | RMS e | RMS e − δ | share of Σe² removed |", "|---|---|---|---|---|---|"]
for (s, c), (es, ds) in sorted(groups.items()):
    es, ds = np.array(es), np.array(ds)
    removed = 1 - (((es - ds) / unit) ** 2).sum() / ((es / unit) ** 2).sum()
    lines.append(f"| {s} | {c} | {len(es)} | {mm(rms(es))} | {mm(rms(es - ds))} | {removed:.3f} |")
out.write_text("\n".join(lines) + "\n")
print(out.read_text())
