"""The rest of the error after the robust shift, e − δ, as a training target and as
methods scored beside dice's (experiments/vo-sim/tune-rest-target.sh).

The +shift methods model E[eeᵀ | δ] = δδᵀ + Cov(e − δ) but put dice's R, a covariance
of the whole error e, in the second term's place, so that on an occluded frame the
occluder's error is counted twice: in δδᵀ and in R. A network trained on e − δ learns
the second term itself.

`rest_target.py set TRAIN OUT` writes OUT, a copy of the merged training set TRAIN
(reproduce-paper's) whose labels are e − δ, δ each frame's row of its sub-set's
robust-shift.csv (its frames hard links to TRAIN's), and
OUT/rest-factor.json, c_rest = (1/Np) Σ (e − δ)ᵀ B⁻¹ (e − δ) over it, the Cramér–Rao
factor of the rest (over the whole set: the training split's factor would differ only
by its validation blocks).

`rest_target.py score REST_RUN RUN SCORED OUT` scores, on each loop under SCORED (scored
with RUN by experiments/vo-sim/score-loops.sh), beside RUN's constant and headline, the methods
`rest+shift`, R_rest + δδᵀ, and `rest+cramer-rao+shift`, ½(R_rest + c_rest·B) + δδᵀ,
R_rest REST_RUN's covariances, into OUT/LOOP (file:NAME.csv methods, experiments/vo-sim/file_methods.py).

`rest_target.py diagnose RUN TRAIN SCORED OUT REPORT` asks, before any network trained on
e − δ is scored, what covariances of the rest could give at best, on the loops under SCORED (scored
with RUN), into OUT/LOOP, with a table of mean APE ratios and LL per scenario in REPORT:
`oracle-rest+shift`, each class's second moment of e − δ on the loop itself plus δδᵀ (not
a method: it knows the loop's errors), and `constant-rest+shift`, the second moment of
e − δ over TRAIN (merged, as reproduce-paper makes it) plus δδᵀ (a method: fitted on
training data only, no network, no bound).
"""
import csv
import json
import os
import shutil
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from file_methods import each_loop, labelled_errors, loops, read_covariances, score_loop  # noqa: E402
from tuning_table import SCENARIOS  # noqa: E402

SETS = ["static", "white-wall", "dynamic", "dynamic-2"]
# The methods `diagnose` compares, as the loops' reports name them.
DIAGNOSED = ["dice+cramer-rao+shift", "cramer-rao+shift", "file:oracle-rest+shift.csv", "file:constant-rest+shift.csv"]


def shifts(path):
    return {r["frame"]: np.array([float(r[f"d{k}"]) for k in range(3)]) for r in csv.DictReader(open(path))}


def make_set(train, out):
    train, out = Path(train), Path(out)
    out.mkdir(parents=True, exist_ok=True)
    delta = {}
    for s in SETS:
        delta.update({f"{s}/{f}": d for f, d in shifts(train / s / "robust-shift.csv").items()})
        if not (out / s).exists():  # hard links: the frames are TRAIN's, not copied
            shutil.copytree(train / s, out / s, copy_function=os.link)
    bounds = read_covariances(train / "cramer-rao.csv")
    rows = list(csv.DictReader(open(train / "labels.csv")))
    total, n = 0.0, 0
    tmp = out / "labels.csv.tmp"
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0].keys()))
        w.writeheader()
        for r in rows:
            rest = np.array([float(r[f"e{k}"]) for k in range(3)]) - delta[r["frame"]]
            for k in range(3):
                r[f"e{k}"] = repr(float(rest[k]))
            w.writerow(r)
            total += rest @ np.linalg.solve(bounds[r["frame"]], rest)
            n += 1
    os.replace(tmp, out / "labels.csv")
    (out / "cramer-rao.csv").write_bytes((train / "cramer-rao.csv").read_bytes())
    (out / "rest-factor.json").write_text(json.dumps({"scale": total / (3 * n), "n": n}) + "\n")
    print(f"wrote {n} rest errors e − δ to {out}/labels.csv; c_rest = {total / (3 * n):.3f}")


def score(rest_run, run, scored, out):
    c_rest = json.load(open(Path(rest_run).parents[2] / "train-rest/rest-factor.json"))["scale"]  # WORK/rest/seed-S/run
    for loop, dest, rest, bounds in each_loop(Path(rest_run).resolve(), scored, out):
        d = shifts(loop / "data/robust-shift.csv")
        methods = {
            "rest+shift": {f: r + np.outer(d[f], d[f]) for f, r in rest.items()},
            "rest+cramer-rao+shift": {f: 0.5 * (r + c_rest * bounds[f]) + np.outer(d[f], d[f]) for f, r in rest.items()},
        }
        score_loop(Path(run).resolve(), loop.resolve(), dest.resolve(), methods, "constant,dice+cramer-rao+shift")
        print(f"scored {loop.name}", flush=True)


def rest_errors(data):
    """A data set's e − δ, N×3, with its labels.csv rows and its shifts by frame (robust-shift.csv)."""
    e, rows = labelled_errors(data)
    d = shifts(Path(data) / "robust-shift.csv")
    return e - np.array([d[r["frame"]] for r in rows]), rows, d


def diagnose(run, train, scored, out, report):
    rest = np.concatenate([rest_errors(Path(train) / s)[0] for s in SETS])
    constant_rest = rest.T @ rest / len(rest)
    ratios = {}
    for loop in loops(scored):
        r, rows, d = rest_errors(loop / "data")
        cls = np.array([row["class"] for row in rows])
        second = {c: r[cls == c].T @ r[cls == c] / (cls == c).sum() for c in set(cls)}
        methods = {
            "oracle-rest+shift": {row["frame"]: second[row["class"]] + np.outer(d[row["frame"]], d[row["frame"]]) for row in rows},
            "constant-rest+shift": {row["frame"]: constant_rest + np.outer(d[row["frame"]], d[row["frame"]]) for row in rows},
        }
        dest = Path(out) / loop.name
        dest.mkdir(parents=True, exist_ok=True)
        ev, tr = score_loop(Path(run).resolve(), loop.resolve(), dest.resolve(), methods,
                            "constant,dice+cramer-rao+shift,cramer-rao+shift")
        ape = {m["method"]: m["ape_mean"] for m in tr["methods"]}
        ll = {m["method"]: m["ll"] for m in ev["methods"]}
        scenario = loop.name.rsplit("-", 2)[0]
        for m in DIAGNOSED:
            ratios.setdefault((m, scenario), []).append((ape[m] / ape["constant"], ll.get(m, float("nan")) - ll["constant"]))
        print(f"scored {loop.name}", flush=True)
    lines = [f"# Covariances of the rest e − δ at best, on {scored}", "",
             "Produced by `experiments/vo-sim/rest_target.py diagnose` before any network trained on e − δ was scored (no choice is made on it). "
             "Per scenario: the mean APE ratio to the constant (worst loop), then the mean LL margin over the constant. "
             "oracle-rest+shift knows each class's second moment of e − δ on the loop itself (not a method); "
             "constant-rest+shift is the training set's second moment of e − δ, the same on every frame, plus δδᵀ.", "",
             "| method | " + " | ".join(SCENARIOS) + " |", "|---" * 4 + "|"]
    for m in DIAGNOSED:
        cells = []
        for sc in SCENARIOS:
            v = np.array(ratios[(m, sc)])
            cells.append(f"APE {v[:, 0].mean():.2f} ({v[:, 0].max():.2f}); LL {v[:, 1].mean():+.2f}")
        lines.append(f"| {m.removeprefix('file:').removesuffix('.csv')} | " + " | ".join(cells) + " |")
    Path(report).write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    {"set": make_set, "score": score, "diagnose": diagnose}[sys.argv[1]](*sys.argv[2:])
