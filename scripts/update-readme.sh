#!/usr/bin/env bash
# Splices generated output into README.md between its markers, so that no number
# in the README is typed by hand:
#   <!-- demo-table -->   … <!-- /demo-table -->    from demo/table.txt (scripts/demo.sh)
#   <!-- sim-results -->  … <!-- /sim-results -->   from results/sim-light.md (scripts/reproduce-sim.sh)
#   <!-- bench-cello -->  … <!-- /bench-cello -->   from results/bench-cello.txt (scripts/bench-cello.sh)
#   <!-- bench -->        … <!-- /bench -->         from results/bench.txt (scripts/bench.sh)
#   <!-- memory -->       … <!-- /memory -->        from results/memory.txt (scripts/bench-memory.sh)
#   <!-- table1 -->       … <!-- /table1 -->        from results/table1.md, else table1-quick.md
#   <!-- table2 -->       … <!-- /table2 -->        from results/table2.md, else table2-quick.md
#   <!-- table3 -->       … <!-- /table3 -->        from results/table3.md, else table3-quick.md
#                                                  (scripts/reproduce-paper.sh)
set -euo pipefail
cd "$(dirname "$0")/.."
python3 - <<'PY'
import re, pathlib
readme = pathlib.Path("README.md")
text = readme.read_text()
def splice(text, tag, body):
    pattern = re.compile(rf"(<!-- {tag} -->\n).*?(<!-- /{tag} -->)", re.S)
    if not pattern.search(text):
        raise SystemExit(f"README.md has no <!-- {tag} --> markers")
    return pattern.sub(lambda m: m.group(1) + body.rstrip() + "\n" + m.group(2), text)
demo = pathlib.Path("demo/table.txt")
if demo.exists():
    text = splice(text, "demo-table", "```\n" + demo.read_text().rstrip() + "\n```")
sim = pathlib.Path("results/sim-light.md")
if sim.exists():
    body = "\n".join(sim.read_text().splitlines()[2:])
    text = splice(text, "sim-results", body)
for tag, name in [("bench-cello", "bench-cello.txt"), ("bench", "bench.txt"), ("memory", "memory.txt")]:
    bench = pathlib.Path("results") / name
    if bench.exists():
        text = splice(text, tag, "```\n" + bench.read_text().rstrip() + "\n```")
for tag in ["table1", "table2", "table3"]:
    table = next((p for p in map(pathlib.Path, [f"results/{tag}.md", f"results/{tag}-quick.md"]) if p.exists()), None)
    if table:
        text = splice(text, tag, "\n".join(table.read_text().splitlines()[2:]))
readme.write_text(text)
PY
