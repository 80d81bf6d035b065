#!/usr/bin/env bash
# The paper's experiment (Sec. V, Table I) on the simulated visual-odometry sensor:
# training sets of the static, white-wall and dynamic (two) scenarios (one floor), test
# sets Dynamic, White-wall and Unseen-Dynamic, training with configs/vo.json, and
# the mean LL of the constant, Cramér–Rao (the alignment's own covariance), CELLO
# and dice covariances on each test set, with Spearman's correlation of each
# method's trace with the squared error (results/table1.md); then the loop-closure
# experiment (Sec. V-F): each test set's odometry closed onto its true end with
# each method's covariances, scored by the absolute position error
# (results/table2.md, with the trajectories drawn in results/fig7-SET.png); and the
# familiarity guard (issue 7): the LL of each class of frames (clean, blank,
# occluded) for the constant, dice and the guarded dice (results/table3.md).
# Usage: scripts/reproduce-paper.sh [--quick] [WORKDIR]   (default: runs/paper, runs/paper-quick)
set -euo pipefail
cd "$(dirname "$0")/.."
quick=0
if [[ "${1:-}" == "--quick" ]]; then quick=1; shift; fi
work=${1:-$( ((quick)) && echo runs/paper-quick || echo runs/paper )}
if (( quick )); then n_train=300; n_test=200; epochs=20; out=results/table1-quick.md; out2=results/table2-quick.md; out3=results/table3-quick.md; figs=$work
else n_train=1500; n_test=500; epochs=100; out=results/table1.md; out2=results/table2.md; out3=results/table3.md; figs=results; fi
cargo build --release -q --workspace --all-targets  # the same build as the tests
dice=target/release/dice
rm -rf "$work"
mkdir -p "$work/train" results
: > "$work/sensor.txt"
start=$(date +%s)
# Two dynamic sets (two paths): people are the rarest lesson, a few crossings per set.
train_sets="static:static:101 white-wall:white-wall:102 dynamic:dynamic:103 dynamic-2:dynamic:104"
for t in $train_sets; do
    IFS=: read -r name scenario seed <<< "$t"
    echo "training set $name:" >> "$work/sensor.txt"
    "$dice" simulate vo --out "$work/train/$name" --scenario "$scenario" --n "$n_train" --seed "$seed" | tee -a "$work/sensor.txt"
done
# One labelled data set of them all, frames named relative to it.
head -1 "$work/train/static/labels.csv" > "$work/train/labels.csv"
for t in $train_sets; do
    name=${t%%:*}
    tail -n +2 "$work/train/$name/labels.csv" | sed "s|^frames/|$name/frames/|" >> "$work/train/labels.csv"
done
seed=200
for s in dynamic white-wall unseen-dynamic; do
    seed=$((seed + 1))
    echo "test set $s:" >> "$work/sensor.txt"
    "$dice" simulate vo --out "$work/test-$s" --scenario "$s" --n "$n_test" --seed "$seed" | tee -a "$work/sensor.txt"
done
simulated=$(date +%s)
"$dice" train --config configs/vo.json --data "$work/train" --out "$work/run" --epochs "$epochs"
trained=$(date +%s)
for s in dynamic white-wall unseen-dynamic; do
    "$dice" eval --model "$work/run" --data "$work/test-$s" --guard --group-by class \
        --baseline "constant,file:$work/test-$s/cramer-rao.csv,cello" | tee "$work/eval-$s.txt"
    "$dice" eval --model "$work/run" --data "$work/test-$s" --guard --group-by class --each-member \
        --baseline "constant,file:$work/test-$s/cramer-rao.csv,cello" --json > "$work/eval-$s.json"
    "$dice" trajectory --model "$work/run" --data "$work/test-$s/tum" \
        --baseline "constant,file:$work/test-$s/tum/cramer-rao.csv,cello" \
        --plot "$figs/fig7-$s.png" --out "$work/trajectories-$s" | tee "$work/trajectory-$s.txt"
    # Not a method: each class's second moment E[eeᵀ] measured on this very test set, what
    # a covariance that knows only a frame's class gives (Table II's last row).
    python3 - "$work/test-$s" <<'ORACLE'
import csv, sys
import numpy as np
d = sys.argv[1]
rows = list(csv.DictReader(open(f"{d}/labels.csv")))
e = {r["frame"]: np.array([float(r[f"e{k}"]) for k in range(3)]) for r in rows}
second = {c: np.mean([np.outer(e[r["frame"]], e[r["frame"]]) for r in rows if r["class"] == c], axis=0)
          for c in {r["class"] for r in rows}}
with open(f"{d}/tum/class-oracle.csv", "w") as out:
    out.write("frame," + ",".join(f"cov_{i}_{j}" for i in range(3) for j in range(i, 3)) + "\n")
    for r in rows:
        m = second[r["class"]]
        out.write(r["frame"].replace("frames/", "rgb/") + "," + ",".join(f"{m[i, j]:e}" for i in range(3) for j in range(i, 3)) + "\n")
ORACLE
    "$dice" trajectory --model "$work/run" --data "$work/test-$s/tum" \
        --baseline "constant,file:$work/test-$s/tum/cramer-rao.csv,cello,file:$work/test-$s/tum/class-oracle.csv" --json > "$work/trajectory-$s.json"
done
python3 - "$work" "$out" "$out2" "$out3" "$figs" "$n_train" "$n_test" "$((simulated - start))" "$((trained - simulated))" <<'PY'
import json, os, sys
def cpu():
    name = next((l.split(':', 1)[1].strip() for l in open('/proc/cpuinfo') if l.startswith('model name')), 'an unknown CPU')
    return f"{os.cpu_count()} cores, {name}"
work, out, out2, out3, figs, n_train, n_test, t_sim, t_train = sys.argv[1:10]
sets = [("dynamic", "Dynamic"), ("white-wall", "White-wall"), ("unseen-dynamic", "Unseen-Dynamic")]
names = {"dice": "dice", "constant": "constant", "cello": "CELLO"}
evals = {s: json.load(open(f"{work}/eval-{s}.json"))["methods"] for s, _ in sets}
def label(m):
    if m.startswith("dice#"):
        return f"dice, network {m[5:]} alone"
    if m.endswith("class-oracle.csv"):
        return "class oracle"
    return "Cramér–Rao" if m.startswith("file:") else names.get(m, m)
order = ["constant", "Cramér–Rao", "CELLO", "dice"]
def markdown(header, rows):
    """A markdown table: the header cells, then (name, cells) rows."""
    return ["| " + " | ".join(header) + " |", "|---" * len(header) + "|"] + [f"| {n} | " + " | ".join(c) + " |" for n, c in rows]
def per_set(results, names, cell):
    """One row per method name, one column per test set, cell(method's result) in each."""
    return markdown(["method"] + [t for _, t in sets],
                    [(n, [cell(next(m for m in results[s] if label(m["method"]) == n)) for s, _ in sets]) for n in names])
members = [label(m["method"]) for m in evals["dynamic"] if m["method"].startswith("dice#")]
def table(key, fmt, extra=()):
    return per_set(evals, order + list(extra), lambda m: "-" if m[key] is None else fmt.format(m[key]))
lines = [
    "# Table I on the simulated visual-odometry sensor",
    "",
    f"Produced by `scripts/reproduce-paper.sh` on {cpu()}: {n_train} measurements each of the",
    f"static, white-wall and two dynamic sets to train on, {n_test} per test set; one floor.",
    f"Simulation took {t_sim} s, training (configs/vo.json) {t_train} s.",
    "",
    "The sensor's errors, as `dice simulate vo` reported them (clean: no occluder, under 5 % blank):",
    "",
    "```",
    open(f"{work}/sensor.txt").read().rstrip(),
    "```",
    "",
    f"Mean log-likelihood of the test errors (nats; higher is better). dice is the ensemble of {len(members)}",
    "networks that configs/vo.json trains (seeds 0, 1, …, each holding back its own validation blocks); the last rows score each alone:",
    "",
    *table("ll", "{:.2f}", members),
    "",
    "Mean LL of the worst tenth of the test errors:",
    "",
    *table("ll_worst_decile", "{:.2f}"),
    "",
    "Spearman's rank correlation of tr R with the squared error (\"-\": a constant):",
    "",
    *table("spearman", "{:.3f}"),
]
open(out, "w").write("\n".join(lines) + "\n")
print("\n".join(lines))

trajs = {s: json.load(open(f"{work}/trajectory-{s}.json"))["methods"] for s, _ in sets}
def table2(fmt):
    return per_set(trajs, ["odometry"] + order + ["class oracle"], fmt)
lines = [
    "# Table II on the simulated visual-odometry sensor",
    "",
    "Produced by `scripts/reproduce-paper.sh` with the model of table 1: each test set's odometry",
    "closed onto the true motion from its first frame to its last (σ = 1 mm, 1 mrad) with each",
    "method's covariances (Eq. 17, `dice trajectory`); odometry is the dead-reckoned chain. The class",
    "oracle is not a method: each frame gets its class's (clean, blank, occluded) second moment of the",
    "error measured on the test set itself: what a covariance that knows only each frame's class gives.",
    "",
    "Absolute position error, mean ± standard error over the poses (metres; lower is better):",
    "",
    *table2(lambda m: f"{m['ape_mean']:.4f} ± {m['ape_standard_error']:.4f}"),
    "",
    "Mean absolute yaw error (degrees):",
    "",
    *table2(lambda m: f"{m['rotation_mean'] * 57.29577951308232:.3f}"),
    "",
    "Trajectories: " + ", ".join(f"[{t}]({os.path.relpath(f'{figs}/fig7-{s}.png', os.path.dirname(out2))})" for s, t in sets) + ".",
]
open(out2, "w").write("\n".join(lines) + "\n")
print("\n".join(lines))

guard = json.load(open(f"{work}/run/familiarity.json"))
classes = ["clean", "blank", "occluded"]
def table3(s):
    by = {m["method"]: m for m in evals[s]}
    n = {c: by["dice"]["classes"].get(c, {}).get("n", 0) for c in classes}
    cells = lambda m: [f"{m['ll']:.3f}", f"{m['ll_worst_decile']:.2f}"] + [
        f"{m['classes'][c]['ll']:.3f}" if c in m["classes"] else "-" for c in classes]
    return markdown(["method", "all", "worst decile"] + [f"{c} (n = {n[c]})" for c in classes],
                    [(name, cells(by[name])) for name in ["constant", "dice", "dice+guard"]])
lines = [
    "# The familiarity guard on the simulated visual-odometry sensor",
    "",
    "Produced by `scripts/reproduce-paper.sh` with the model of table 1. The guard's threshold τ is the",
    f"{guard['quantile']} quantile of the novelty over the {guard['calibration_split']} split ({guard['calibration_n']} frames),",
    f"with k = {guard['neighbours']} neighbours among {len(guard['reference'])} training frames. `dice+guard` is",
    "`dice eval --guard`; classes are labels.csv's `class` column (clean: no occluder and under 5 % blank).",
    "",
    "Mean LL per class of frames (nats; higher is better):",
]
for s, t in sets:
    lines += ["", f"{t}:", "", *table3(s)]
open(out3, "w").write("\n".join(lines) + "\n")
print("\n".join(lines))
PY
