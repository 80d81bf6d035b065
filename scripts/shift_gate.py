"""The shift gate's rule and how often it fires (scripts/tune-shift-gate.sh).

Appends to OUT, for loops scored by scripts/score-loops.sh under each DIR (one per
training seed, DIR = WORK/gate/seed-SEED/loops):

- the places dice+cramer-rao+shift and dice+cramer-rao+shift+gate miss the bar, per
  training seed, and the verdict of the rule in tune-shift-gate.sh (tuning_table.rule_lines);
- per scenario and class of frames, the share of frames on which the gate fires,
  δᵀ(c·B)⁻¹δ > χ²₃(0.999), computed here from each loop's robust-shift.csv and
  cramer-rao.csv and the run's factor c (an independent check of what the Rust method
  does: the quantile by bisection on χ²₃'s closed-form CDF, not statrs).

Usage: shift_gate.py OUT DIR...
"""
import csv
import json
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from tuning_table import rule_lines  # noqa: E402

BASE, GATE = "dice+cramer-rao+shift", "dice+cramer-rao+shift+gate"
PAIRS = [(i, j) for i in range(3) for j in range(i, 3)]


def chi2_3_cdf(x):
    """P(χ²₃ ≤ x) = erf(√(x/2)) − √(2x/π) e^{−x/2}."""
    return math.erf(math.sqrt(x / 2)) - math.sqrt(2 * x / math.pi) * math.exp(-x / 2)


def chi2_3_quantile(level):
    lo, hi = 0.0, 100.0
    for _ in range(200):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if chi2_3_cdf(mid) < level else (lo, mid)
    return lo


def rows(path):
    return {r["frame"]: r for r in csv.DictReader(open(path))}


def gate_distances(data, scale):
    """(class, δᵀ(c·B)⁻¹δ) of each frame of the data set `data`."""
    shifts, bounds = rows(data / "robust-shift.csv"), rows(data / "cramer-rao.csv")
    out = []
    for frame, label in rows(data / "labels.csv").items():
        d = np.array([float(shifts[frame][f"d{k}"]) for k in range(3)])
        b = np.zeros((3, 3))
        for i, j in PAIRS:
            b[i, j] = b[j, i] = float(bounds[frame][f"cov_{i}_{j}"])
        out.append((label["class"], float(d @ np.linalg.solve(scale * b, d))))
    return out


def main(out, dirs):
    out = Path(out)
    lines = rule_lines(dirs, BASE, GATE, "scripts/tune-shift-gate.sh")
    threshold = chi2_3_quantile(0.999)
    scale = json.load(open(Path(dirs[0]).parents[2] / "run/cramer-rao.json"))["scale"]
    fired = {}
    for loop in sorted(Path(dirs[0]).iterdir()):
        if not (loop / "data/labels.csv").exists():
            continue
        scenario = loop.name.rsplit("-", 2)[0]
        for c, m in gate_distances(loop / "data", scale):
            fired.setdefault((scenario, c), []).append(m > threshold)
    lines += ["", f"Frames on which the gate fires, δᵀ(c·B)⁻¹δ > χ²₃(0.999) = {threshold:.3f}, with training seed 0's "
              f"factor c = {scale:.3f}, per scenario and class:", "",
              "| scenario | class | frames | gated |", "|---|---|---|---|"]
    for (scenario, c), f in sorted(fired.items()):
        lines.append(f"| {scenario} | {c} | {len(f)} | {sum(f)} ({100 * sum(f) / len(f):.1f} %) |")
    out.write_text(out.read_text() + "\n".join(lines) + "\n")
    print(out.read_text())


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2:])
