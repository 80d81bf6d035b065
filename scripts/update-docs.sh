#!/usr/bin/env bash
# Splices generated output into the pages between their markers, so that no number
# in them is typed by hand. A page is README.md, docs/*.md or experiments/*/*.md; each
# marker may stand in any of them, and one whose source does not exist is left as it is.
#   <!-- demo-table -->   from demo/table.txt (scripts/demo.sh)
#   <!-- sim-results -->  from experiments/light-sim/results/sim-light.md (its reproduce-sim.sh)
#   <!-- bench -->, <!-- bench-cello -->, <!-- memory -->, <!-- bag-memory -->, <!-- python-bench -->
#                         from experiments/speed/results/NAME.txt (scripts/bench.sh, experiments/speed/*.sh)
#   <!-- NAME -->         any other: from experiments/vo-sim/results/NAME.md or
#                         experiments/real/results/NAME.md, written by the study's driver that
#                         its page names (table1-3 and loops: NAME-quick.md where NAME.md is absent)
set -euo pipefail
cd "$(dirname "$0")/.."
python3 - <<'PY'
import pathlib, re

def code(path):
    return "```text\n" + path.read_text().rstrip() + "\n```"

def without_title(path):
    return "\n".join(path.read_text().splitlines()[2:])

speed = pathlib.Path("experiments/speed/results")
vo = pathlib.Path("experiments/vo-sim/results")
sources = {"demo-table": (pathlib.Path("demo/table.txt"), code),
           "sim-results": (pathlib.Path("experiments/light-sim/results/sim-light.md"), without_title)}
for tag, name in [("bench-cello", "bench-cello.txt"), ("bench", "bench.txt"), ("memory", "memory.txt"),
                  ("bag-memory", "bag-memory.txt"), ("python-bench", "python-bench.txt")]:
    sources[tag] = (speed / name, code)
for path in sorted([*vo.glob("*.md"), *pathlib.Path("experiments/real/results").glob("*.md")]):
    tag = path.stem.removesuffix("-quick")
    full = path.parent / f"{tag}.md"
    sources[tag] = (full if full.exists() else path, without_title)

pages = [pathlib.Path("README.md"), *sorted(pathlib.Path("docs").glob("*.md")),
         *sorted(pathlib.Path("experiments").glob("*/*.md"))]
found = set()
for page in pages:
    text = page.read_text()
    for tag, (path, body) in sources.items():
        pattern = re.compile(rf"(<!-- {tag} -->\n).*?(<!-- /{tag} -->)", re.S)
        if pattern.search(text):
            found.add(tag)
            if path.exists():
                text = pattern.sub(lambda m: m.group(1) + body(path).rstrip() + "\n" + m.group(2), text)
    page.write_text(text)
missing = sorted(set(sources) - found)
if missing:
    raise SystemExit(f"no <!-- TAG --> markers for {', '.join(missing)} in README.md, docs/ or experiments/")
PY
