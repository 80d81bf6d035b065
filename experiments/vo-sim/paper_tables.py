"""Tables I–III and the per-loop listing of experiments/vo-sim/reproduce-paper.sh, from the
JSON that experiments/vo-sim/score-loops.sh wrote for every tuning and test loop (and, where
WORK/final* hold some, the final loops drawn once after every choice was frozen; a
drawn.txt in each says when).

Usage: python3 experiments/vo-sim/paper_tables.py WORK SUFFIX N_TRAIN N_TEST T_SIM T_TRAIN
(SUFFIX is "" or "-quick"; results go to experiments/vo-sim/results/table1SUFFIX.md and so on).
Plain Python: no third-party package is needed.
"""
import json
import os
import shutil
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from tuning_table import HEADLINE, HEADLINE_HISTORY, bar_misses  # noqa: E402

work, suffix, n_train, n_test, t_sim, t_train = sys.argv[1:7]
work = Path(work)
scenarios = [("dynamic", "Dynamic"), ("white-wall", "White-wall"), ("unseen-dynamic", "Unseen-Dynamic")]


def cpu():
    name = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), "an unknown CPU")
    return f"{os.cpu_count()} cores, {name}"


def label(method):
    if method.startswith("dice#"):
        return f"dice, network {method[5:]} alone"
    if method.endswith("class-oracle.csv"):
        return "class oracle"
    if method.startswith("file:"):
        return "Cramér–Rao (raw bound)"
    return {"cramer-rao": "Cramér–Rao (scaled)", "cello": "CELLO"}.get(method, method)


def loops(kind):
    """Per scenario, each loop's (name, eval methods by label, trajectory methods by label)."""
    out = {s: [] for s, _ in scenarios}
    for d in sorted((work / kind).iterdir()):
        if not d.is_dir():
            continue
        scenario, seed, floor = d.name.rsplit("-", 2)
        ev = {label(m["method"]): m for m in json.load(open(d / "eval.json"))["methods"]}
        tr = {label(m["method"]): m for m in json.load(open(d / "trajectory.json"))["methods"]}
        out[scenario].append((f"seed {seed}, floor {floor}", ev, tr, d))
    return out


def markdown(header, rows):
    return ["| " + " | ".join(header) + " |", "|---" * len(header) + "|"] + [
        "| " + " | ".join(r) + " |" for r in rows]


def summary(values, fmt):
    """mean (min..max) of a list."""
    return f"{fmt.format(sum(values) / len(values))} ({fmt.format(min(values))}..{fmt.format(max(values))})"


def per_scenario(results, methods, key, fmt, better, where="ev"):
    """One row per method, one column per scenario: mean (min..max) over the loops and,
    but for the constant, on how many loops it beats the constant."""
    rows = []
    for m in methods:
        cells = [m]
        for s, _ in scenarios:
            ls = results[s]
            pick = (lambda l: l[1]) if where == "ev" else (lambda l: l[2])
            vals = [pick(l)[m][key] for l in ls if m in pick(l) and pick(l)[m][key] is not None]
            if not vals:
                cells.append("-")
                continue
            cell = summary(vals, fmt)
            if m != "constant":
                wins = sum(better(pick(l)[m][key], pick(l)["constant"][key]) for l in ls)
                cell += f", {wins}/{len(ls)}"
            cells.append(cell)
        rows.append(cells)
    return markdown(["method"] + [t for _, t in scenarios], rows)


test, tuning = loops("test"), loops("tuning")
any_loop = next(iter(test["dynamic"]))
members = sorted(m for m in any_loop[1] if m.startswith("dice, network"))
order = ["constant", "Cramér–Rao (raw bound)", "Cramér–Rao (scaled)", "cramer-rao+shift", "CELLO", "dice", "dice+guard",
         "dice+cramer-rao", "dice+cramer-rao+shift", HEADLINE]
n_test_loops = {s: len(test[s]) for s, _ in scenarios}
higher = lambda a, b: a > b
lower = lambda a, b: a < b
factor = json.load(open(work / "run" / "cramer-rao.json"))
factor_rest = json.load(open(work / "run-rest" / "cramer-rao-rest.json"))
meta = json.load(open(work / "run" / "model.json"))
cap = meta.get("variance_ceiling")
if cap:
    c = "the training data's largest squared errors, c_k (" + ", ".join(f"{c:.3g}" for c in cap) + ")"
    ceiling = {"clip": f"its variances capped at {c}",
               "sqrt": f"its variances above {c}, brought down to √(c_k R_kk)"}[meta.get("variance_ceiling_map", "clip")]
else:
    ceiling = "without a variance ceiling"

lines = [
    "# Table I on the simulated visual-odometry sensor",
    "",
    f"Produced by `experiments/vo-sim/reproduce-paper.sh` on {cpu()}: {n_train} measurements each of the",
    f"static, white-wall and two dynamic sets to train on (floor 7), {n_test} per loop.",
    f"Simulation of the training sets took {t_sim} s, training (configs/vo.json, then configs/vo-rest.json, the headline's networks) {t_train} s.",
    f"Test loops per scenario: {', '.join(f'{t} {n_test_loops[s]}' for s, t in scenarios)} (half on floor 7,",
    "half on floor 9, which no training set shows); they were drawn apart from the tuning loops and no",
    "choice was made on them. Each cell: the mean over the test loops (min..max), then on how many",
    "loops the method beats the constant covariance.",
    "",
    "The training sets' errors, as `dice simulate vo` reported them (clean: no occluder, under 5 % blank):",
    "",
    "```text",
    open(work / "sensor.txt").read().rstrip(),
    "```",
    "",
    f"Mean log-likelihood of the test errors (nats; higher is better). dice is the ensemble of {len(members)}",
    f"networks that configs/vo.json trains, {ceiling}; the last rows score each network alone. Cramér–Rao (raw",
    "bound) is the alignment's own σ̂²(JᵀJ)⁻¹; Cramér–Rao (scaled) is the bound times the one factor",
    f"c = {factor['scale']:.3f} fitted on the {factor['n']} training samples (the paper's empirical factor);",
    "dice+cramer-rao is ½(R + c·σ̂²(JᵀJ)⁻¹), the scaled bound as one more member of the ensemble",
    "(chosen over dice alone on fresh tuning loops by experiments/vo-sim/tune-headline.sh); the +shift methods add",
    "δδᵀ, δ = z − z_robust the odometry's own shift from its robust re-estimate (robust-shift.csv)",
    "(dice+cramer-rao+shift chosen over dice+cramer-rao on fresh tuning loops by experiments/vo-sim/tune-robust-shift.sh);",
    f"{HEADLINE} is the headline method, ½(R_rest + c_rest·B) + δδᵀ with R_rest the networks of configs/vo-rest.json,",
    "trained on the rest e − δ of the same training set, and c_rest = "
    f"{factor_rest['scale']:.3f} the bound's factor fitted on it (chosen over",
    "dice+cramer-rao+shift on fresh tuning loops by experiments/vo-sim/tune-rest-target.sh):",
    "",
    *per_scenario(test, order + members, "ll", "{:.2f}", higher),
    "",
    "Mean LL of the worst tenth of the test errors:",
    "",
    *per_scenario(test, order, "ll_worst_decile", "{:.2f}", higher),
    "",
    "Spearman's rank correlation of ln|R| with eᵀM⁻¹e, M the loop's second moment of the error",
    "(unit-free; \"-\": a constant; the count is of loops where it is positive):",
    "",
]
spearman_rows = []
for m in order[1:]:
    cells = [m]
    for s, _ in scenarios:
        vals = [l[1][m]["spearman"] for l in test[s] if m in l[1] and l[1][m]["spearman"] is not None]
        cells.append(summary(vals, "{:.3f}") + f", {sum(v > 0 for v in vals)}/{len(vals)}" if vals else "-")
    spearman_rows.append(cells)
lines += markdown(["method"] + [t for _, t in scenarios], spearman_rows)
Path(f"experiments/vo-sim/results/table1{suffix}.md").write_text("\n".join(lines) + "\n")
print("\n".join(lines))

traj_order = ["odometry", "constant", "Cramér–Rao (raw bound)", "Cramér–Rao (scaled)", "cramer-rao+shift", "CELLO", "dice",
              "dice+cramer-rao", "dice+cramer-rao+shift", HEADLINE, "class oracle"]
figs = Path("experiments/vo-sim/results") if not suffix else work
for s, _ in scenarios:
    first = test[s][0][3] / "fig7.png"
    if first.exists():
        shutil.copy(first, figs / f"fig7-{s}.png")
ratio_rows = []
for m in traj_order[2:-1]:
    cells = [m]
    for s, _ in scenarios:
        rs = [l[2][m]["ape_mean"] / l[2]["constant"]["ape_mean"] for l in test[s]]
        cells.append(summary(rs, "{:.2f}") + f", {sum(r < 1 for r in rs)}/{len(rs)} below 1")
    ratio_rows.append(cells)
lines = [
    "# Table II on the simulated visual-odometry sensor",
    "",
    "Produced by `experiments/vo-sim/reproduce-paper.sh` with the model of table 1: each test loop's odometry",
    "closed onto the true motion from its first frame to its last (σ = 1 mm, 1 mrad) with each",
    "method's covariances (Eq. 17, `dice trajectory`); odometry is the dead-reckoned chain. The class",
    "oracle is not a method: each frame gets its class's (clean, blank, occluded) second moment of the",
    "error measured on the loop itself. The spread is over loops (the poses of one loop are correlated,",
    "so their standard error would overstate what one loop says).",
    "",
    "Absolute position error over the test loops, metres: mean (min..max), then on how many loops the",
    "method's is below the constant's:",
    "",
    *per_scenario(test, traj_order, "ape_mean", "{:.4f}", lower, where="tr"),
    "",
    "The ratio of each method's APE to the constant's, loop by loop: mean (min..max):",
    "",
    *markdown(["method"] + [t for _, t in scenarios], ratio_rows),
    "",
    "Mean absolute yaw error over the test loops (degrees):",
    "",
]
yaw = []
for m in traj_order:
    cells = [m]
    for s, _ in scenarios:
        cells.append(summary([l[2][m]["rotation_mean"] * 57.29577951308232 for l in test[s]], "{:.3f}"))
    yaw.append(cells)
lines += markdown(["method"] + [t for _, t in scenarios], yaw)
lines += ["", "Trajectories of the first test loop of each scenario, closed with the constant, the scaled bound, CELLO, "
          "dice, dice+cramer-rao+shift and the headline (`experiments/vo-sim/draw-fig7.sh`): " + ", ".join(
    f"[{t}]({os.path.relpath(figs / f'fig7-{s}.png', 'experiments/vo-sim')})" for s, t in scenarios) + "."]
Path(f"experiments/vo-sim/results/table2{suffix}.md").write_text("\n".join(lines) + "\n")
print("\n".join(lines))

guard = json.load(open(work / "run" / "familiarity.json"))
classes = ["clean", "blank", "occluded"]
lines = [
    "# The familiarity guard on the simulated visual-odometry sensor",
    "",
    "Produced by `experiments/vo-sim/reproduce-paper.sh` with the model of table 1. The guard's threshold τ is the",
    f"{guard['quantile']} quantile of the novelty over the {guard['calibration_split']} split ({guard['calibration_n']} frames),",
    f"with k = {guard['neighbours']} neighbours among {len(guard['reference'])} training frames. `dice+guard` is",
    "`dice eval --guard`; classes are labels.csv's `class` column (clean: no occluder and under 5 % blank).",
    "",
    "Mean LL per class of frames over the test loops (nats; mean of the loops' class means; frames counted over all loops):",
]
for s, t in scenarios:
    rows = []
    n = {c: sum(l[1]["dice"]["classes"].get(c, {}).get("n", 0) for l in test[s]) for c in classes}
    for m in ["constant", "dice", "dice+guard"]:
        cells = [m, "{:.3f}".format(sum(l[1][m]["ll"] for l in test[s]) / len(test[s]))]
        for c in classes:
            vals = [l[1][m]["classes"][c]["ll"] for l in test[s] if c in l[1][m]["classes"]]
            cells.append("{:.3f}".format(sum(vals) / len(vals)) if vals else "-")
        rows.append(cells)
    lines += ["", f"{t}:", "", *markdown(["method", "all"] + [f"{c} (n = {n[c]})" for c in classes], rows)]
Path(f"experiments/vo-sim/results/table3{suffix}.md").write_text("\n".join(lines) + "\n")
print("\n".join(lines))

lines = [
    "# Every loop of experiments/vo-sim/reproduce-paper.sh",
    "",
    "Mean LL (nats) of the constant and CELLO, then for dice, `dice+cramer-rao` (the scaled bound as one",
    "more member), `dice+cramer-rao+shift` (that plus the robust shift's δδᵀ) and",
    f"`{HEADLINE}` (the same with the networks trained on e − δ, the headline method) the mean",
    "LL and the APE ratio to the constant, and the headline's worst-decile LL against the constant's.",
    "Tuning loops are where choices are made; test loops are reported.",
]
groups = [("Tuning loops", "tuning", tuning), ("Test loops", "test", test)]
# experiments/vo-sim/score-loops.sh RUN WORK/final… after every choice was frozen; drawn.txt says when.
for final in sorted(work.glob("final*")):
    drawn = (final / "drawn.txt").read_text().strip() if (final / "drawn.txt").exists() else "drawn once"
    groups.append((f"Final loops on floors no other loop shows ({drawn})", final.name, loops(final.name)))


def bar(results, m):
    """The fresh-loop bar for method m on a group of loops, per scenario (no loop failing it,
    tuning_table.bar_misses; its APE ratio to the constant below 1 on average), and whether it
    holds in all of them."""
    cells, held = [], True
    for s, _ in scenarios:
        below = sum(ev[m]["ll"] < ev["constant"]["ll"] for _, ev, _, _ in results[s])
        ratios = [tr[m]["ape_mean"] / tr["constant"]["ape_mean"] for _, _, tr, _ in results[s]]
        mean = sum(ratios) / len(ratios)
        held &= mean < 1 and not any(bar_misses(ev, tr, m) for _, ev, tr, _ in results[s])
        cells.append(f"LL below the constant's on {below} of {len(ratios)}; APE ratio {mean:.2f} (max {max(ratios):.2f})")
    return cells + ["held" if held else "missed"]


bar_rows = [[short, m, *bar(results, m)] for _, short, results in groups[1:] for m in HEADLINE_HISTORY]
lines += ["", "The fresh-loop bar on the test loops and on each final draw (WORK/final*): on every loop the",
          "method's mean LL at least the constant's; per scenario its mean APE ratio to the constant below 1,",
          "and at most 1.25 on every loop.", "", *markdown(["loops", "method", *(t for _, t in scenarios), "bar"], bar_rows)]
for kind, _, results in groups:
    rows = []
    for s, t in scenarios:
        for name, ev, tr, _ in results[s]:
            rows.append([t, name, f"{ev['constant']['ll']:.2f}", f"{ev['CELLO']['ll']:.2f}",
                         *(cell for m in HEADLINE_HISTORY for cell in (
                             f"{ev[m]['ll']:.2f}", f"{tr[m]['ape_mean'] / tr['constant']['ape_mean']:.2f}")),
                         f"{ev[HEADLINE]['ll_worst_decile']:.2f} / {ev['constant']['ll_worst_decile']:.2f}"])
    lines += ["", f"{kind}:", "", *markdown(
        ["scenario", "loop", "LL constant", "LL CELLO",
         *(h for m in HEADLINE_HISTORY for h in (f"LL {m}", f"APE {m} / constant")),
         f"worst decile {HEADLINE} / constant"], rows)]
Path(f"experiments/vo-sim/results/loops{suffix}.md").write_text("\n".join(lines) + "\n")
print("\n".join(lines))
