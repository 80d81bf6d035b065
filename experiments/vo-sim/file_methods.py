"""Covariances computed outside dice, scored by `dice eval` and `dice trajectory` as
`file:` methods on loops that experiments/vo-sim/score-loops.sh simulated (shared by the
score-*.py scripts of the tuning levers).

`score_loop` writes each method's covariances as NAME.csv under OUT/LOOP (and under
OUT/LOOP/tum with the TUM sequence's frame names), then the reports eval.json and
trajectory.json there, in which each is the method `file:NAME.csv` on every loop, so
that experiments/vo-sim/tuning_table.py reads it as OUT@file:NAME.csv.
"""
import csv
import json
import subprocess
from pathlib import Path

import numpy as np

DICE = Path("target/release/dice").resolve()
PAIRS = [(i, j) for i in range(3) for j in range(i, 3)]


def read_covariances(path):
    """frame → 3×3 covariance, from a covariance CSV (upper triangle by rows)."""
    covs = {}
    for row in csv.DictReader(open(path)):
        m = np.zeros((3, 3))
        for i, j in PAIRS:
            m[i, j] = m[j, i] = float(row[f"cov_{i}_{j}"])
        covs[row["frame"]] = m
    return covs


def write_covariances(path, covs, rename=lambda f: f):
    with open(path, "w") as f:
        f.write("frame," + ",".join(f"cov_{i}_{j}" for i, j in PAIRS) + "\n")
        for frame, m in covs.items():
            f.write(rename(frame) + "," + ",".join(repr(float(m[i, j])) for i, j in PAIRS) + "\n")


def labelled_errors(data):
    """A data set's errors, N×3, with its labels.csv rows."""
    rows = list(csv.DictReader(open(Path(data) / "labels.csv")))
    return np.array([[float(r[f"e{k}"]) for k in range(3)] for r in rows]), rows


def ceiling_and_bound_factor(run, train):
    """The variance ceiling cₖ = maxₙ eₙₖ² of TRAIN's labels (printed), and the factor c
    of the run's scaled Cramér–Rao bound."""
    e, _ = labelled_errors(train)
    cap = (e ** 2).max(axis=0)
    print(f"variance ceiling {cap} (the training set's largest squared error per component)")
    return cap, json.load(open(Path(run) / "cramer-rao.json"))["scale"]


def loops(scored):
    """The loops experiments/vo-sim/score-loops.sh scored under SCORED."""
    return sorted(p for p in Path(scored).iterdir() if (p / "data/labels.csv").exists())


def predicted(run, data, path, *options):
    """The run's covariances on the frames of `data` (`dice predict OPTIONS`, kept as `path`)."""
    subprocess.run([DICE, "predict", "--model", run, *options, data, "-o", path], check=True)
    return read_covariances(path)


def each_loop(run, scored, out):
    """For each loop under SCORED: the loop, its folder OUT/LOOP (made), dice's covariances
    on its frames (kept as OUT/LOOP/dice.csv) and its Cramér–Rao bounds."""
    for loop in loops(scored):
        dest = Path(out) / loop.name
        dest.mkdir(parents=True, exist_ok=True)
        yield loop, dest, predicted(run, loop / "data", dest / "dice.csv"), read_covariances(loop / "data/cramer-rao.csv")


def score_loop(run, loop, dest, methods, baselines):
    """Scores `methods` (name → frame → covariance) beside dice's `baselines` on `loop`;
    returns the eval and trajectory reports."""
    tum = dest / "tum"
    tum.mkdir(parents=True, exist_ok=True)
    for name, covs in methods.items():
        write_covariances(dest / f"{name}.csv", covs)
        write_covariances(tum / f"{name}.csv", covs, lambda f: f.replace("frames/", "rgb/"))
    every = ",".join([baselines] + [f"file:{name}.csv" for name in methods])
    reports = []
    for cwd, command, data, report in [(dest, "eval", loop / "data", "eval.json"),
                                       (tum, "trajectory", loop / "data/tum", "trajectory.json")]:
        text = subprocess.run([DICE, command, "--data", data, "--model", run, "--baseline", every, "--json"],
                              cwd=cwd, check=True, capture_output=True, text=True).stdout
        (dest / report).write_text(text)
        reports.append(json.loads(text))
    return reports
