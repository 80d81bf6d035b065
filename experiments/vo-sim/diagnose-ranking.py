#!/usr/bin/env python3
"""Can the network tell one crossing from another? The loop closure moves a loop's
accumulated error onto its stretches in proportion to their covariances, so what it
needs is each crossing's size against the others' (experiments/vo-sim/results/closure-diagnosis.md).
This measures, for each CONFIG trained as one network (its `ensemble` set to 1) on
`experiments/vo-sim/reproduce-paper.sh`'s training set, how often it orders two crossings of one
sequence as their own errors do:

- on the training set's own dynamic sets (in sample: the crossings it was fitted on,
  its validation blocks among them), and
- on the Dynamic and Unseen-Dynamic tuning loops (crossings it has not seen).

A crossing is a stretch of consecutive occluded frames; dice's size of it is the
mean of ln det R over its frames, its own size ln det of its errors' second moment.
Beside the networks, the same count for the crossings' mean occluded fraction
(labels.csv's `occluded`: how much of the frame the occluder covers, which a
network sees), not a method: whether coverage alone ranks the crossings; and for the
alignment's own Cramér–Rao bound σ̂²(JᵀJ)⁻¹ (cramer-rao.csv), which sees the pair as
aligned as no network input does: whether it would be worth feeding the network, alone
and added to each network's size with a weight fitted on the training sets.
Concordance 1/2 is a coin. No choice is made on these loops; experiments/vo-sim/results/ranking-diagnosis.md.

With --anchored each CONFIG's network corrects the bound instead of predicting R
itself: R = C R' Cᵀ, C Cᵀ = c·σ̂²(JᵀJ)⁻¹ the scaled bound's Cholesky factor and R' the
network's LDL output. Eq. 13 for e under R is Eq. 13 for the whitened error C⁻¹e under
R' plus ln det C, which is fixed by the data, so that network is trained by `dice train`
on a copy of the training set whose errors are C⁻¹e (WORKDIR/train-anchored, the frames
hard-linked), and ln det R = ln det R' + ln det c·σ̂²(JᵀJ)⁻¹.

Usage: experiments/vo-sim/diagnose-ranking.py [--crowded] [--anchored] WORKDIR CONFIG...   (WORKDIR/train
is made by `reproduce-paper.sh [--crowded] --sets-only` where absent; needs target/release/dice)
"""
import csv
import json
import statistics as st
import subprocess
import sys
from pathlib import Path

from stretch_stats import PAIRS, agreeing, labels, log_det, second_moment, stretches

dice = "target/release/dice"
args = sys.argv[1:]
flags = set()
while args and args[0] in ("--crowded", "--anchored"):
    flags.add(args.pop(0))
crowded, anchored = "--crowded" in flags, "--anchored" in flags
work, configs = Path(args[0]), [Path(c) for c in args[1:]]


def run(*args):
    subprocess.run([str(a) for a in args], check=True, stdout=subprocess.DEVNULL)


if not (work / "train/labels.csv").exists():
    run("bash", "experiments/vo-sim/reproduce-paper.sh", *(["--crowded"] if crowded else []), "--sets-only", work)
frames, *specs = subprocess.run(["bash", "-c", "source experiments/vo-sim/training-sets.sh; echo $loop_frames $tuning_loops"],
                                capture_output=True, text=True, check=True).stdout.split()
loops = []
for spec in specs:
    scenario, seed, floor = spec.split(":")
    if scenario == "white-wall":
        continue  # no crossings
    d = work / "loops" / f"{scenario}-{seed}-{floor}"
    if not (d / "labels.csv").exists():
        run(dice, "simulate", "vo", "--out", d, "--scenario", scenario, "--n", frames, "--seed", seed, "--floor-seed", floor)
    loops.append((scenario, d))
groups = [("training sets (in sample)", [d.parent for d in sorted(work.glob("train/dynamic*/labels.csv"))]),
          ("Dynamic tuning loops", [d for s, d in loops if s == "dynamic"]),
          ("Unseen-Dynamic tuning loops", [d for s, d in loops if s == "unseen-dynamic"])]


def crossings(rows):
    return [(a, b) for a, b in stretches(rows) if rows[a]["class"] == "occluded"]


def concordance(size_of):
    """Per group: the pairs of crossings of one sequence ordered as their own sizes, then
    the same over any two of the group's crossings, whatever their sequence."""
    out = []
    for _, seqs in groups:
        within, sizes = [0, 0], []
        for seq in seqs:
            rows = labels(seq / "labels.csv")
            own = [(size_of(seq, rows, a, b), log_det(second_moment(rows[a:b]))) for a, b in crossings(rows)]
            within = [u + v for u, v in zip(within, agreeing(own))]
            sizes += own
        out.append((within, agreeing(sizes)))
    return out


# What a window of frames over the whole crossing could see and one frame or pair cannot:
# its length and its peak coverage (from the labels, not methods).
table = [("mean occluded fraction (labels.csv; not a method)",
          concordance(lambda seq, rows, a, b: st.mean(float(r["occluded"]) for r in rows[a:b]))),
         ("largest occluded fraction (labels.csv; not a method)",
          concordance(lambda seq, rows, a, b: max(float(r["occluded"]) for r in rows[a:b]))),
         ("crossing length in frames (labels.csv; not a method)", concordance(lambda seq, rows, a, b: b - a))]
# The alignment's own covariance σ̂²(JᵀJ)⁻¹ (cramer-rao.csv, one row per labels.csv row): its
# residual and its Hessian see the frame pair as aligned, which no network input does.
bound = {}


def bound_size(seq, rows, a, b):
    if seq not in bound:
        bound[seq] = [log_det([float(c[f"cov_{i}_{j}"]) for i, j in PAIRS]) for c in labels(seq / "cramer-rao.csv")]
    return st.mean(bound[seq][a:b])


table.append(("Cramér–Rao bound σ̂²(JᵀJ)⁻¹, mean ln det (cramer-rao.csv; the alignment's own)", concordance(bound_size)))


def whitened(e, u):
    """C⁻¹e for the Cholesky factor C of the symmetric 3×3 matrix whose upper triangle is u."""
    a, b, c, d, f, g = u
    l00 = a ** 0.5
    l10, l20 = b / l00, c / l00
    l11 = (d - l10 * l10) ** 0.5
    l21 = (f - l20 * l10) / l11
    l22 = (g - l20 * l20 - l21 * l21) ** 0.5
    w0 = e[0] / l00
    w1 = (e[1] - l10 * w0) / l11
    return [w0, w1, (e[2] - l20 * w0 - l21 * w1) / l22]


def make_anchored_set():
    """WORKDIR/train-anchored: the training set with each error e replaced by C⁻¹e, C Cᵀ the
    scaled bound, c = (1/3N) Σ eᵀσ̂²(JᵀJ)⁻¹e its maximum-likelihood factor on the set."""
    out = work / "train-anchored"
    if (out / "labels.csv").exists():
        return out
    rows, bounds = labels(work / "train/labels.csv"), labels(work / "train/cramer-rao.csv")
    assert [r["frame"] for r in rows] == [b["frame"] for b in bounds], "cramer-rao.csv rows differ from labels.csv's"
    raw = [whitened([float(r[f"e{k}"]) for k in range(3)], [float(b[f"cov_{i}_{j}"]) for i, j in PAIRS])
           for r, b in zip(rows, bounds)]
    scale = (sum(x * x for w in raw for x in w) / (3 * len(raw))) ** -0.5
    out.mkdir(exist_ok=True)
    for sub in (work / "train").iterdir():  # hard links: dice refuses frames that leave the set by a symlink
        if sub.is_dir() and not (out / sub.name).exists():
            subprocess.run(["cp", "-al", str(sub), str(out / sub.name)], check=True)
    with open(out / "labels.csv.tmp", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        for r, w in zip(rows, raw):
            writer.writerow({**r, **{f"e{k}": repr(w[k] * scale) for k in range(3)}})
    (out / "labels.csv.tmp").rename(out / "labels.csv")
    return out


data = make_anchored_set() if anchored else work / "train"
for config in configs:
    name = config.stem + ("-anchored" if anchored else "")
    cfg = json.loads(config.read_text())
    cfg["ensemble"] = 1
    (work / name).mkdir(parents=True, exist_ok=True)
    (work / name / "config.json").write_text(json.dumps(cfg, indent=2))
    # A config already trained and predicted here is reused (remove WORKDIR/NAME to train it
    # again); an interrupted training is resumed from its last checkpoint.
    done = work / name / "predicted"
    if not done.exists():
        if (work / name / "run/checkpoint.json").exists():
            run(dice, "train", "--resume", work / name / "run")
        else:
            subprocess.run(["rm", "-rf", str(work / name / "run")], check=True)
            run(dice, "train", "--config", work / name / "config.json", "--data", data, "--out", work / name / "run")
    predicted = {}
    for _, seqs in groups:
        for seq in seqs:
            out = work / name / f"{seq.parent.name}-{seq.name}.csv"
            if not done.exists():
                run(dice, "predict", "--model", work / name / "run", seq, "-o", out)
            predicted[seq] = [log_det([float(p[f"cov_{i}_{j}"]) for i, j in PAIRS]) for p in labels(out)]
    done.touch()
    own = lambda seq, rows, a, b: st.mean(predicted[seq][a:b])
    if anchored:  # ln det C R' Cᵀ = ln det R' + ln det σ̂²(JᵀJ)⁻¹ + 3 ln c, the same c for every frame
        table.append((f"`{config}`, one network correcting the bound",
                      concordance(lambda seq, rows, a, b: own(seq, rows, a, b) + bound_size(seq, rows, a, b))))
        continue
    table.append((f"`{config}`, one network", concordance(own)))
    # Does the bound add to what the network ranks? Its size plus w times the bound's, w the
    # one of a grid that orders most pairs of the training sets' crossings (in sample only).
    def joint(w):
        return lambda seq, rows, a, b: own(seq, rows, a, b) + w * bound_size(seq, rows, a, b)
    w = max((k / 4 for k in range(13)), key=lambda w: concordance(joint(w))[0][1][0])
    table.append((f"`{config}` + w × bound, w = {w:g} fitted in sample", concordance(joint(w))))

lines = ["# Can the network rank crossings? In sample against unseen", "",
         f"Produced by `experiments/vo-sim/diagnose-ranking.py {' '.join(sys.argv[1:])}`: each config trained "
         f"as one network{' correcting the bound' if anchored else ''} on `reproduce-paper.sh{' --crowded' if crowded else ''}`'s training set; per group, the pairs of crossings of one "
         "sequence that a size orders as their own errors do (ln det of their second moment), and that "
         "share (1/2: a coin), then the same over any two crossings of the group, whatever their "
         "sequence (more pairs; the floors' textures differ between sequences). No choice is made on these loops.", "",
         "| size | " + " | ".join(f"{g}: within a sequence | {g}: any two" for g, _ in groups) + " |",
         "|---|" + "---|" * 2 * len(groups)]
share = lambda a, t: f"{a} of {t} ({a / t:.2f})" if t else "-"
lines += [f"| {label} | " + " | ".join(f"{share(*w)} | {share(*p)}" for w, p in row) + " |" for label, row in table]
Path(f"experiments/vo-sim/results/ranking-diagnosis{'-crowded' if crowded else ''}{'-anchored' if anchored else ''}.md").write_text("\n".join(lines) + "\n")
print("\n".join(lines))
