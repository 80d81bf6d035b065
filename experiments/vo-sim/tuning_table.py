#!/usr/bin/env python3
"""Rows of the tuning-loop comparison (experiments/vo-sim/results/tuning.md's format), computed from
scored loops (experiments/vo-sim/score-loops.sh's eval.json and trajectory.json).

Usage: experiments/vo-sim/tuning_table.py OUT TITLE NAME=DIR[@METHOD]...

Per scenario, over the loops in DIR: dice's mean LL minus the constant's (mean, worst
loop), the same for the worst-decile LL, and the APE ratio dice/constant (mean, worst
loop); then, in a second table, the mean LL of dice and of the constant themselves
(the constant is fitted on each run's own training set, so margins of runs trained
on different sets compare dice against different constants); then, in a third, the
loops that fail the per-loop bar of the fresh-loop protocol (dice's mean LL below
the constant's, or its loop-closed APE above 1.25 times the constant's). Where a
variant names a METHOD (e.g. `dice+cramer-rao`), that method of the loops' reports is
read in dice's place.
"""
import json
import re
import sys
from pathlib import Path

SCENARIOS = ["dynamic", "white-wall", "unseen-dynamic"]
# The method the tables lead with and the fresh-loop bar is judged on: ½(R_rest + c_rest·B) + δδᵀ,
# the networks trained on e − δ (configs/vo-rest.json, experiments/vo-sim/score-rest-run.sh), which
# experiments/vo-sim/tune-rest-target.sh's rule chose over dice+cramer-rao+shift, ½(R + c·B) + δδᵀ, which
# experiments/vo-sim/tune-robust-shift.sh's had chosen over dice+cramer-rao, ½(R + c·B), which
# experiments/vo-sim/tune-headline.sh's had chosen over dice alone. The tables list all four.
HEADLINE = "rest+cramer-rao+shift"
HEADLINE_HISTORY = ["dice", "dice+cramer-rao", "dice+cramer-rao+shift", HEADLINE]


def recorded_loops(loops_md):
    """The full study's per-loop rows of LOOPS_MD (experiments/vo-sim/results/loops.md): (Scenario,
    seed, floor) → {column header: cell}, from every table whose first columns are scenario and loop."""
    recorded, header = {}, None
    for line in open(loops_md):
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if cells[:2] == ["scenario", "loop"]:
            header = cells
        elif header and len(cells) == len(header) and (m := re.fullmatch(r"seed (\d+), floor (\d+)", cells[1])):
            recorded[(cells[0], int(m[1]), int(m[2]))] = dict(zip(header, cells))
    return recorded


def loops(d, named=False):
    """Per scenario, each loop's (eval, trajectory) reports by method, from the loop folders in d
    (a final draw's drawn.txt, or a folder with neither report, beside them is not a loop; a
    folder with only one of them is an error)."""
    out = {s: [] for s in SCENARIOS}
    reports = lambda p: [(p / r).exists() for r in ("eval.json", "trajectory.json")]
    for loop in sorted(p for p in Path(d).iterdir() if p.is_dir() and any(reports(p))):
        if not all(reports(loop)):
            sys.exit(f"tuning_table: {loop} holds only one of eval.json and trajectory.json: score it again")
        ev = {m["method"]: m for m in json.load(open(loop / "eval.json"))["methods"]}
        tr = {m["method"]: m for m in json.load(open(loop / "trajectory.json"))["methods"]}
        out[loop.name.rsplit("-", 2)[0]].append((ev, tr, loop.name) if named else (ev, tr))
    return out


def bar_misses(e, t, m):
    """Why method m fails the per-loop bar on a loop whose eval and trajectory reports are e and
    t (its mean LL below the constant's, its loop-closed APE above 1.25 times the constant's):
    empty where it passes."""
    return [w for w, bad in [("LL", e[m]["ll"] < e["constant"]["ll"]),
                             (f"APE {t[m]['ape_mean'] / t['constant']['ape_mean']:.2f}",
                              t[m]["ape_mean"] > 1.25 * t["constant"]["ape_mean"])] if bad]


def places_missed(d, m):
    """Places method m misses the bar on the loops of d: failing loops, then scenarios whose
    mean APE ratio is 1 or more."""
    count = 0
    for v in loops(d).values():
        count += sum(bool(bar_misses(e, t, m)) for e, t in v)
        count += sum(t[m]["ape_mean"] / t["constant"]["ape_mean"] for _, t in v) / len(v) >= 1
    return count


def mean_ape_ratio(d, m):
    """Method m's APE ratio to the constant, averaged over every loop of d."""
    ratios = [t[m]["ape_mean"] / t["constant"]["ape_mean"] for v in loops(d).values() for _, t in v]
    return sum(ratios) / len(ratios)


def rule_lines(dirs, base, lever, script):
    """The rule of the later lever scripts, as lines of markdown ending in its verdict: over
    DIRS (one per training seed, each path holding `seed-SEED`), LEVER replaces BASE as the
    headline if, summed over training seeds 0, 1 and 2, it misses the bar in fewer places
    (places_missed) and for no single seed in more; on equal sums (and no seed worse), if
    its mean APE ratio to the constant over the loops and seeds is lower. With other seeds
    nothing is decided."""
    lines = ["", "Places each method misses the bar (failing loops plus scenarios whose mean APE ratio is 1 or more), "
             "and its mean APE ratio to the constant over the loops:", "",
             f"| training seed | {base} | {lever} |", "|---|---|---|"]
    total, ratio, worse, seeds = [0, 0], [0.0, 0.0], False, []
    for d in dirs:
        n = [places_missed(d, base), places_missed(d, lever)]
        r = [mean_ape_ratio(d, base), mean_ape_ratio(d, lever)]
        seeds.append(str(d).rsplit("seed-", 1)[1].split("/")[0])
        lines.append(f"| {seeds[-1]} | {n[0]} (APE {r[0]:.3f}) | {n[1]} (APE {r[1]:.3f}) |")
        total = [total[0] + n[0], total[1] + n[1]]
        ratio = [ratio[0] + r[0] / len(dirs), ratio[1] + r[1] / len(dirs)]
        worse |= n[1] > n[0]
    lines.append(f"| all | {total[0]} (APE {ratio[0]:.3f}) | {total[1]} (APE {ratio[1]:.3f}) |")
    if sorted(seeds) != ["0", "1", "2"]:
        verdict = f"training seeds {', '.join(seeds)} only: the rule needs 0, 1 and 2, so nothing is decided."
    elif not worse and (total[1] < total[0] or total[1] == total[0] and ratio[1] < ratio[0]):
        verdict = f"{lever} replaces {base} as the headline method."
    else:
        verdict = f"{base} stays the headline method."
    return lines + ["", f"By the rule ({script}): " + verdict]


def bar_cells(d, m):
    """Per scenario, over the loops in d: how many fail the bar for method m, its mean APE
    ratio to the constant, and the smallest margin of its mean LL over the constant's."""
    cells = []
    for v in loops(d).values():
        failed = sum(bool(bar_misses(e, t, m)) for e, t in v)
        ratio = sum(t[m]["ape_mean"] / t["constant"]["ape_mean"] for _, t in v) / len(v)
        margin = min(e[m]["ll"] - e["constant"]["ll"] for e, _ in v)
        cells.append(f"{failed} of {len(v)} fail; APE {ratio:.2f}; LL margin ≥ {margin:+.2f}")
    return cells


def failures(d, m):
    """Per scenario: how many loops fail the bar, and which (seed-floor, and why)."""
    cells = []
    for s, v in loops(d, named=True).items():
        failed = []
        for e, t, name in v:
            why = bar_misses(e, t, m)
            if why:
                failed.append(f"{name.rsplit('-', 2)[1]}/{name.rsplit('-', 2)[2]}: {', '.join(why)}")
        cells.append(f"{len(failed)} of {len(v)}" + (f" ({'; '.join(failed)})" if failed else ""))
    return cells


def margins(d, m):
    cells = []
    for s, v in loops(d).items():
        ll = [e[m]["ll"] - e["constant"]["ll"] for e, _ in v]
        wd = [e[m]["ll_worst_decile"] - e["constant"]["ll_worst_decile"] for e, _ in v]
        ape = [t[m]["ape_mean"] / t["constant"]["ape_mean"] for _, t in v]
        cells.append(f"LL {sum(ll)/len(ll):+.2f} ({min(ll):+.2f}); worst10 {sum(wd)/len(wd):+.2f} ({min(wd):+.2f}); "
                     f"APE {sum(ape)/len(ape):.2f} ({max(ape):.2f})")
    return cells


def absolute(d, m):
    cells = []
    for s, v in loops(d).items():
        mean = lambda k: sum(e[k]["ll"] for e, _ in v) / len(v)
        worst = min(e[m]["ll"] for e, _ in v)
        cells.append(f"dice {mean(m):.2f} (worst loop {worst:.2f}); constant {mean('constant'):.2f}")
    return cells


def table(runs, cell):
    lines = ["| variant | " + " | ".join(SCENARIOS) + " |", "|---" * (len(SCENARIOS) + 1) + "|"]
    lines += [f"| {name} | " + " | ".join(cell(d, m)) + " |" for name, d, m in runs]
    return lines


if __name__ == "__main__":
    out, title = sys.argv[1], sys.argv[2]
    variants = [a.split("=", 1) for a in sys.argv[3:]]
    runs = [(name, *(spec.rsplit("@", 1) if "@" in spec else (spec, "dice"))) for name, spec in variants]
    lines = [f"# {title}", "", __doc__.split("\n\n")[2].replace("\n", " ").strip(), ""]
    lines += table(runs, margins) + ["", "Mean LL over the tuning loops:", ""] + table(runs, absolute)
    lines += ["", "Loops failing the per-loop bar (seed/floor: why):", ""] + table(runs, failures)
    Path(out).write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
