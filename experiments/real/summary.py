#!/usr/bin/env python3
"""The real-sensor benchmark's summary: for each OUT folder of scripts/reproduce-real.sh
(its real.json), per method the LL above the constant covariance's and the APE ratio to
it, as mean ± standard deviation over the held folds, and on how many folds the LL is
above; then one verdict line per sequence computed from them. Writes
experiments/real/results/real-summary.md (or the --as name; spliced into the README and the pages by
scripts/update-docs.sh) and copies each OUT/real.md to results/real-NAME.md.

Usage: experiments/real/summary.py [--as real-NAME] [--verdicts-as real-NAME] NAME=OUT [NAME=OUT ...]
(from the repository root; --as names the summary file, default real-summary;
--verdicts-as also writes the verdict lines alone, for the README)
"""
import json
import shutil
import statistics
import sys
from pathlib import Path

results = Path("experiments/real/results")


def spread(values, fmt="+.3f"):
    if len(values) > 1:
        return f"{statistics.mean(values):{fmt}} ± {statistics.stdev(values):.{fmt[-2]}f}"
    return f"{values[0]:{fmt}}"


args = sys.argv[1:]
summary, verdicts = "real-summary", None
while args[:1] in (["--as"], ["--verdicts-as"]):
    if args[0] == "--as":
        summary = args[1]
    else:
        verdicts = args[1]
    args = args[2:]
reports = []
for arg in args:
    name, out = arg.split("=", 1)
    report = json.loads((Path(out) / "real.json").read_text())
    shutil.copy(Path(out) / "real.md", results / f"real-{name}.md")
    rows = [r for r in report["rows"] if r["method"] != "odometry"]
    constant = {r["fold"]: r["ll"] for r in rows if r["method"] == "constant"}
    table = {}
    for method in dict.fromkeys(r["method"] for r in rows):
        mine = [r for r in rows if r["method"] == method]
        gain = [r["ll"] - constant[r["fold"]] for r in mine]
        ratios = [r["ape_ratio"] for r in mine if r["ape_ratio"] is not None]
        table[method] = (gain, ratios)
    reports.append((name, table))

methods = list(dict.fromkeys(m for _, table in reports for m in table))
lines = ["# The real-sensor benchmark, summarised", "",
         "| method | " + " | ".join(f"{n}: LL − constant's | {n}: APE / constant" for n, _ in reports) + " |",
         "|---|" + "---|---|" * len(reports)]
for m in methods:
    cells = []
    for _, table in reports:
        if m not in table:
            cells += ["", ""]
            continue
        gain, ratios = table[m]
        above = sum(g > 0 for g in gain)
        cells += [f"{spread(gain)} ({above}/{len(gain)} above)" if m != "constant" else "0",
                  spread(ratios, ".2f")]
    lines.append(f"| {m} | " + " | ".join(cells) + " |")
lines += ["", "(mean ± standard deviation over the held folds, nats a sample; in brackets the folds whose LL is "
          "above the constant's)", ""]
verdict_lines = []
for name, table in reports:
    gains = {m: g for m, (g, _) in table.items() if m != "constant"}
    dice, cello = statistics.mean(gains["dice"]), statistics.mean(gains["cello"])
    best = max(gains, key=lambda m: statistics.mean(gains[m]))
    verdict_lines.append(
        f"verdict, {name}: dice alone is {'above' if dice > 0 else 'below'} the constant covariance's LL by "
        f"{abs(dice):.3f} nats a sample ({sum(g > 0 for g in gains['dice'])} of {len(gains['dice'])} folds above) "
        f"and {'above' if dice > cello else 'below'} CELLO's by {abs(dice - cello):.3f}, its loop closure's APE "
        f"{spread(table['dice'][1], '.2f')} times the constant's; best LL on average: {best} "
        f"({statistics.mean(gains[best]):+.3f})")
lines += verdict_lines
(results / f"{summary}.md").write_text("\n".join(lines) + "\n")
if verdicts:
    (results / f"{verdicts}.md").write_text("\n".join(["# The verdicts of " + summary, ""] + verdict_lines) + "\n")
print("\n".join(lines))
