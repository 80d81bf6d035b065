#!/usr/bin/env python3
"""Rows of the tuning-loop comparison (results/tuning.md's format), computed from
scored loops (scripts/score-loops.sh's eval.json and trajectory.json).

Usage: scripts/tuning_table.py OUT TITLE NAME=DIR...

Per scenario, over the loops in DIR: dice's mean LL minus the constant's (mean, worst
loop), the same for the worst-decile LL, and the APE ratio dice/constant (mean, worst
loop); then, in a second table, the mean LL of dice and of the constant themselves
(the constant is fitted on each run's own training set, so margins of runs trained
on different sets compare dice against different constants).
"""
import json
import sys
from pathlib import Path

SCENARIOS = ["dynamic", "white-wall", "unseen-dynamic"]


def loops(d):
    out = {s: [] for s in SCENARIOS}
    for loop in sorted(Path(d).iterdir()):
        ev = {m["method"]: m for m in json.load(open(loop / "eval.json"))["methods"]}
        tr = {m["method"]: m for m in json.load(open(loop / "trajectory.json"))["methods"]}
        out[loop.name.rsplit("-", 2)[0]].append((ev, tr))
    return out


def margins(d):
    cells = []
    for s, v in loops(d).items():
        ll = [e["dice"]["ll"] - e["constant"]["ll"] for e, _ in v]
        wd = [e["dice"]["ll_worst_decile"] - e["constant"]["ll_worst_decile"] for e, _ in v]
        ape = [t["dice"]["ape_mean"] / t["constant"]["ape_mean"] for _, t in v]
        cells.append(f"LL {sum(ll)/len(ll):+.2f} ({min(ll):+.2f}); worst10 {sum(wd)/len(wd):+.2f} ({min(wd):+.2f}); "
                     f"APE {sum(ape)/len(ape):.2f} ({max(ape):.2f})")
    return cells


def absolute(d):
    cells = []
    for s, v in loops(d).items():
        mean = lambda m: sum(e[m]["ll"] for e, _ in v) / len(v)
        worst = min(e["dice"]["ll"] for e, _ in v)
        cells.append(f"dice {mean('dice'):.2f} (worst loop {worst:.2f}); constant {mean('constant'):.2f}")
    return cells


def table(runs, cell):
    lines = ["| variant | " + " | ".join(SCENARIOS) + " |", "|---" * (len(SCENARIOS) + 1) + "|"]
    lines += [f"| {name} | " + " | ".join(cell(d)) + " |" for name, d in runs]
    return lines


if __name__ == "__main__":
    out, title = sys.argv[1], sys.argv[2]
    runs = [tuple(a.split("=", 1)) for a in sys.argv[3:]]
    lines = [f"# {title}", "", __doc__.split("\n\n")[2].replace("\n", " ").strip(), ""]
    lines += table(runs, margins) + ["", "Mean LL over the tuning loops:", ""] + table(runs, absolute)
    Path(out).write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
