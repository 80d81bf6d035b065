#!/usr/bin/env python3
"""Why a better LL can come with a worse closed loop: three diagnostics on the tuning
loops of a run (no choice is made on them), written to experiments/vo-sim/results/closure-diagnosis.md.

1. The clean frames' bias: the mean and deviation of each error component over the
   clean frames of the run's training sets, and each tuning loop's APE ratio
   dice/constant when every measured motion is first corrected by that mean
   (`dice trajectory --estimate` of the corrected chain).
2. Correlation within crossings: the lag-1 correlation of e0 over consecutive
   occluded frames, in each dynamic training set and on each tuning loop, and the
   share of the loop's accumulated e0 that its occluded frames carry.
3. What a per-frame covariance would need: the APE ratio of two oracles that are
   not methods, both measured on the loop itself (`dice trajectory --baseline
   file:`): the class oracle (each class's second moment of the error) and the
   stretch oracle (each stretch of consecutive non-clean frames gets its own
   second moment, clean frames the clean class's); and, per scenario, over every
   pair of stretches of one loop, how often dice orders the two as their own sizes
   do (dice's size of a stretch: the mean of ln det R over its frames; its own: ln
   det of its second moment).

Usage: experiments/vo-sim/diagnose-closure.py [WORKDIR]   (default runs/crowded, from
`experiments/vo-sim/reproduce-paper.sh --crowded`; needs target/release/dice)
"""
import csv
import json
import math
import statistics as st
import subprocess
import sys
from pathlib import Path

from stretch_stats import PAIRS, agreeing, labels, log_det, second_moment, stretches

work = Path(sys.argv[1] if len(sys.argv) > 1 else "runs/crowded")
dice = "target/release/dice"


def lag1(rows):
    e = [float(r["e0"]) for r in rows]
    pairs = [(e[i], e[i + 1]) for i in range(len(e) - 1) if rows[i]["class"] == rows[i + 1]["class"] == "occluded"]
    if len(pairs) < 3:
        return float("nan")
    a, b = [p[0] for p in pairs], [p[1] for p in pairs]
    ma, mb = st.mean(a), st.mean(b)
    return sum((x - ma) * (y - mb) for x, y in pairs) / len(pairs) / (st.pstdev(a) * st.pstdev(b))


def trajectory(tum, estimate):
    out = subprocess.run([dice, "trajectory", "--model", str(work / "run"), "--data", str(tum), "--estimate", str(estimate),
                          "--baseline", "constant", "--json", "--camera-mount", "down"],
                         capture_output=True, text=True, check=True).stdout
    return {m["method"]: m["ape_mean"] for m in json.loads(out)["methods"]}


def corrected_chain(tum, bias):
    """The estimate's planar motions minus `bias`, chained again from its first pose."""
    rows = [list(map(float, l.split())) for l in open(tum / "estimate.txt") if l.strip() and not l.startswith("#")]
    poses = [(r[1], r[2], 2 * math.atan2(r[6], r[7])) for r in rows]
    out = [poses[0]]
    for a, b in zip(poses, poses[1:]):
        s, c = math.sin(a[2]), math.cos(a[2])
        dx, dy = b[0] - a[0], b[1] - a[1]
        dth = (b[2] - a[2] + math.pi) % (2 * math.pi) - math.pi
        z = (c * dx + s * dy - bias[0], -s * dx + c * dy - bias[1], dth - bias[2])
        p = out[-1]
        s, c = math.sin(p[2]), math.cos(p[2])
        out.append((p[0] + c * z[0] - s * z[1], p[1] + s * z[0] + c * z[1], p[2] + z[2]))
    path = tum / "estimate-debiased.txt"
    with open(path, "w") as f:
        f.write("# timestamp tx ty tz qx qy qz qw\n")
        for r, p in zip(rows, out):
            f.write(f"{r[0]:.6f} {p[0]:.9f} {p[1]:.9f} 0 0 0 {math.sin(p[2] / 2):.12f} {math.cos(p[2] / 2):.12f}\n")
    return path


def oracle_csv(path, rows, moment):
    with open(path, "w") as f:
        f.write("frame," + ",".join(f"cov_{i}_{j}" for i, j in PAIRS) + "\n")
        for r, m in zip(rows, moment):
            f.write(r["frame"].replace("frames/", "rgb/") + "," + ",".join(f"{v:e}" for v in m) + "\n")
    return path


def oracle_ratios(loop, rows):
    """APE ratios to the constant of the class oracle (the file experiments/vo-sim/score-loops.sh
    wrote) and the stretch oracle, and the loop's stretches as (dice's size, own size)."""
    tum = loop / "data/tum"
    by_class = {c: second_moment([r for r in rows if r["class"] == c]) for c in {r["class"] for r in rows}}
    per_stretch = [by_class[r["class"]] for r in rows]
    own, predicted = [], []
    subprocess.run([dice, "predict", "--model", str(work / "run"), str(loop / "data"), "-o", str(tum / "dice.csv")],
                   capture_output=True, check=True)
    pred = list(csv.DictReader(open(tum / "dice.csv")))
    for a, b in stretches(rows):
        m = second_moment(rows[a:b])
        per_stretch[a:b] = [m] * (b - a)
        own.append(log_det(m))
        predicted.append(st.mean(log_det([float(p[f"cov_{i}_{j}"]) for i, j in PAIRS]) for p in pred[a:b]))
    files = [tum / "class-oracle.csv", oracle_csv(tum / "stretch-oracle.csv", rows, per_stretch)]
    out = subprocess.run([dice, "trajectory", "--model", str(work / "run"), "--data", str(tum), "--json", "--camera-mount", "down",
                          "--baseline", "constant," + ",".join(f"file:{f}" for f in files)],
                         capture_output=True, text=True, check=True).stdout
    ape = {m["method"]: m["ape_mean"] for m in json.loads(out)["methods"]}
    return [ape[f"file:{f}"] / ape["constant"] for f in files], list(zip(predicted, own))


sets = sorted((work / "train").glob("*/labels.csv"))
clean = [r for f in sets for r in labels(f) if r["class"] == "clean"]
bias = [st.mean(float(r[f"e{k}"]) for r in clean) for k in range(3)]
spread = [st.pstdev(float(r[f"e{k}"]) for r in clean) for k in range(3)]
lines = ["# Loop closure against per-frame covariances: three diagnostics", "",
         f"Produced by `experiments/vo-sim/diagnose-closure.py {work}` on the run's tuning loops (no choice is made on them).", "",
         f"Clean frames of the training sets ({len(clean)}): error mean (deviation) per component:",
         ", ".join(f"e{k} {bias[k] * 1e3:+.3f} {unit} ({spread[k] * 1e3:.3f})" for k, unit in enumerate(["mm", "mm", "mrad"])) + ".", "",
         "Lag-1 correlation of e0 over consecutive occluded frames, dynamic training sets: " +
         ", ".join(f"{f.parent.name} {lag1(labels(f)):.2f}" for f in sets if "dynamic" in f.parent.name) + ".", "",
         "APE ratios to the constant; the class and stretch oracles are not methods (they are measured on the loop itself); "
         "a stretch is a run of consecutive frames of one class other than clean.", "",
         "| tuning loop | LL dice / constant | APE dice / constant (m) | ratio | ratio, motions corrected by the clean mean "
         "| lag-1 corr. (occluded) | occluded share of Σe0 | class oracle | stretch oracle |",
         "|---|---|---|---|---|---|---|---|---|"]
concordant = {}
for loop in sorted((work / "tuning").iterdir()):
    ev = {m["method"]: m for m in json.load(open(loop / "eval.json"))["methods"]}
    tum = loop / "data/tum"
    raw, fixed = trajectory(tum, tum / "estimate.txt"), trajectory(tum, corrected_chain(tum, bias))
    rows = labels(loop / "data/labels.csv")
    total = sum(float(r["e0"]) for r in rows)
    occluded = sum(float(r["e0"]) for r in rows if r["class"] == "occluded")
    share = f"{occluded / total:.2f}" if any(r["class"] == "occluded" for r in rows) else "-"
    corr = lag1(rows)
    (by_class, by_stretch), sizes = oracle_ratios(loop, rows)
    tally = concordant.setdefault(loop.name.rsplit("-", 2)[0], [0, 0])
    tally[:] = [u + v for u, v in zip(tally, agreeing(sizes))]
    lines.append(f"| {loop.name} | {ev['dice']['ll']:.2f} / {ev['constant']['ll']:.2f} | {raw['dice']:.3f} / {raw['constant']:.3f} | "
                 f"{raw['dice'] / raw['constant']:.2f} | {fixed['dice'] / fixed['constant']:.2f} | "
                 f"{'-' if math.isnan(corr) else f'{corr:.2f}'} | {share} | {by_class:.2f} | {by_stretch:.2f} |")
lines += ["", "Pairs of stretches of one loop that dice orders as their own sizes: " + ", ".join(
    f"{scenario} {n} of {total}" for scenario, (n, total) in sorted(concordant.items())) + "."]
Path("experiments/vo-sim/results/closure-diagnosis.md").write_text("\n".join(lines) + "\n")
print("\n".join(lines))
