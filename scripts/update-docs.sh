#!/usr/bin/env bash
# Splices generated output into README.md and docs/*.md between their markers,
# so that no number in the docs is typed by hand. Each marker may stand in any
# of those files; a marker whose source does not exist is left as it is.
#   <!-- demo-table -->   from demo/table.txt (scripts/demo.sh)
#   <!-- sim-results -->  from results/sim-light.md (scripts/reproduce-sim.sh)
#   <!-- bench-cello -->  from results/bench-cello.txt (scripts/bench-cello.sh)
#   <!-- bench -->        from results/bench.txt (scripts/bench.sh)
#   <!-- memory -->       from results/memory.txt (scripts/bench-memory.sh)
#   <!-- bag-memory -->   from results/bag-memory.txt (scripts/bench-bag.sh)
#   <!-- python-bench --> from results/python-bench.txt (scripts/bench-python.sh)
#   <!-- tuning -->       from results/tuning.md (scripts/tune.sh)
#   <!-- tuning-pair -->  from results/tuning-pair.md (scripts/tune.sh --out results/tuning-pair.md)
#   <!-- tuning-crowded --> from results/tuning-crowded.md (tuning_table.py on both training sets' tuning loops)
#   <!-- tuning-crowded-pair --> from results/tuning-crowded-pair.md (scripts/tune.sh --out results/tuning-crowded-pair.md runs/crowded …)
#   <!-- tuning-whole-stretches --> from results/tuning-whole-stretches.md (scripts/tune.sh --out results/tuning-whole-stretches.md …)
#   <!-- tuning-bound-mixture --> from results/tuning-bound-mixture.md (scripts/tune-bound-mixture.sh)
#   <!-- tuning-ceiling-fresh --> from results/tuning-ceiling-fresh.md (scripts/tune-ceiling-fresh.sh)
#   <!-- tuning-variance-compression --> from results/tuning-variance-compression.md (scripts/tune-variance-compression.sh)
#   <!-- tuning-headline --> from results/tuning-headline.md (scripts/tune-headline.sh)
#   <!-- draw-odds -->    from results/draw-odds.md (scripts/draw-odds.py)
#   <!-- draw-odds-fresh --> from results/draw-odds-fresh.md (scripts/estimate-draw-odds.sh)
#   <!-- headline-variants -->, <!-- headline-variants-margins -->, <!-- member-widths -->
#                         from results/NAME.md (scripts/look-headline-variants.sh)
#   <!-- tuning-robust-shift -->, <!-- robust-shift-odds -->, <!-- robust-shift-explained -->
#                         from results/NAME.md (scripts/tune-robust-shift.sh)
#   <!-- tuning-shift-gate --> from results/tuning-shift-gate.md (scripts/tune-shift-gate.sh)
#   <!-- rest-oracle -->, <!-- tuning-rest-target -->, <!-- rest-target-loops -->
#                         from results/NAME.md (scripts/rest_target.py diagnose, scripts/tune-rest-target.sh,
#                         scripts/score-rest-target.sh)
#   <!-- closure-diagnosis --> from results/closure-diagnosis.md (scripts/diagnose-closure.py)
#   <!-- ranking-diagnosis --> from results/ranking-diagnosis.md (scripts/diagnose-ranking.py)
#   <!-- ranking-diagnosis-crowded --> from results/ranking-diagnosis-crowded.md (scripts/diagnose-ranking.py --crowded)
#   <!-- ranking-diagnosis-anchored --> from results/ranking-diagnosis-anchored.md (scripts/diagnose-ranking.py --anchored)
#   <!-- seed-spread -->  from results/seed-spread.md (scripts/seed-spread.sh)
#   <!-- seed-ensemble --> from results/seed-ensemble.md (scripts/seed-ensemble.sh)
#   <!-- table1 -->, <!-- table2 -->, <!-- table3 -->, <!-- loops -->
#                         from results/NAME.md, else NAME-quick.md (scripts/reproduce-paper.sh)
set -euo pipefail
cd "$(dirname "$0")/.."
python3 - <<'PY'
import pathlib, re

def code(path):
    return "```text\n" + path.read_text().rstrip() + "\n```"

def without_title(path):
    return "\n".join(path.read_text().splitlines()[2:])

sources = {"demo-table": (pathlib.Path("demo/table.txt"), code),
           "sim-results": (pathlib.Path("results/sim-light.md"), without_title)}
for tag, name in [("bench-cello", "bench-cello.txt"), ("bench", "bench.txt"), ("memory", "memory.txt"),
                  ("bag-memory", "bag-memory.txt"), ("python-bench", "python-bench.txt")]:
    sources[tag] = (pathlib.Path("results") / name, code)
sources["tuning"] = (pathlib.Path("results/tuning.md"), without_title)
sources["tuning-pair"] = (pathlib.Path("results/tuning-pair.md"), without_title)
sources["tuning-crowded"] = (pathlib.Path("results/tuning-crowded.md"), without_title)
sources["tuning-crowded-pair"] = (pathlib.Path("results/tuning-crowded-pair.md"), without_title)
sources["tuning-whole-stretches"] = (pathlib.Path("results/tuning-whole-stretches.md"), without_title)
sources["tuning-bound-mixture"] = (pathlib.Path("results/tuning-bound-mixture.md"), without_title)
sources["tuning-ceiling-fresh"] = (pathlib.Path("results/tuning-ceiling-fresh.md"), without_title)
sources["tuning-variance-compression"] = (pathlib.Path("results/tuning-variance-compression.md"), without_title)
sources["tuning-headline"] = (pathlib.Path("results/tuning-headline.md"), without_title)
sources["draw-odds"] = (pathlib.Path("results/draw-odds.md"), without_title)
sources["draw-odds-fresh"] = (pathlib.Path("results/draw-odds-fresh.md"), without_title)
for tag in ["headline-variants", "headline-variants-margins", "member-widths",
            "tuning-robust-shift", "robust-shift-odds", "robust-shift-explained", "tuning-shift-gate",
            "rest-oracle", "tuning-rest-target", "rest-target-loops"]:
    sources[tag] = (pathlib.Path(f"results/{tag}.md"), without_title)
sources["closure-diagnosis"] = (pathlib.Path("results/closure-diagnosis.md"), without_title)
sources["ranking-diagnosis"] = (pathlib.Path("results/ranking-diagnosis.md"), without_title)
sources["ranking-diagnosis-crowded"] = (pathlib.Path("results/ranking-diagnosis-crowded.md"), without_title)
sources["ranking-diagnosis-anchored"] = (pathlib.Path("results/ranking-diagnosis-anchored.md"), without_title)
sources["seed-spread"] = (pathlib.Path("results/seed-spread.md"), without_title)
sources["seed-ensemble"] = (pathlib.Path("results/seed-ensemble.md"), without_title)
for tag in ["table1", "table2", "table3", "loops"]:
    full = pathlib.Path(f"results/{tag}.md")
    sources[tag] = (full if full.exists() else pathlib.Path(f"results/{tag}-quick.md"), without_title)

found = set()
for doc in [pathlib.Path("README.md"), *sorted(pathlib.Path("docs").glob("*.md"))]:
    text = doc.read_text()
    for tag, (path, body) in sources.items():
        pattern = re.compile(rf"(<!-- {tag} -->\n).*?(<!-- /{tag} -->)", re.S)
        if pattern.search(text):
            found.add(tag)
            if path.exists():
                text = pattern.sub(lambda m: m.group(1) + body(path).rstrip() + "\n" + m.group(2), text)
    doc.write_text(text)
missing = sorted(set(sources) - found)
if missing:
    raise SystemExit(f"no <!-- TAG --> markers for {', '.join(missing)} in README.md or docs/")
PY
