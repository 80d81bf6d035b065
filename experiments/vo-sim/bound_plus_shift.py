"""Writes c·B + δδᵀ per frame as a covariance CSV, for `dice eval|trajectory --baseline file:…`.

Usage: bound_plus_shift.py DATA C OUT_NAME. DATA is a simulated loop's data folder (`dice simulate
vo`): its cramer-rao.csv (the bound B, frames/ keys) and robust-shift.csv (δ), and the same pair
in tum/ (rgb/ keys). Writes DATA/OUT_NAME and DATA/tum/OUT_NAME with c·B + δδᵀ, its upper
triangle row by row as the covariance CSV has it.
"""
import csv
import sys

data, c, name = sys.argv[1], float(sys.argv[2]), sys.argv[3]
pairs = [(i, j) for i in range(3) for j in range(i, 3)]
for folder in (data, f"{data}/tum"):
    bound = {r["frame"]: r for r in csv.DictReader(open(f"{folder}/cramer-rao.csv"))}
    shift = {r["frame"]: r for r in csv.DictReader(open(f"{folder}/robust-shift.csv"))}
    if bound.keys() != shift.keys():
        sys.exit(f"{folder}: cramer-rao.csv and robust-shift.csv name different frames")
    with open(f"{folder}/{name}", "w") as out:
        out.write("frame," + ",".join(f"cov_{i}_{j}" for i, j in pairs) + "\n")
        for frame, b in bound.items():
            d = [float(shift[frame][f"d{k}"]) for k in range(3)]
            out.write(frame + "," + ",".join(f"{c * float(b[f'cov_{i}_{j}']) + d[i] * d[j]:.17e}" for i, j in pairs) + "\n")
