#!/usr/bin/env bash
# The main job on the bundled fixtures: train, eval against the baselines, predict.
# Usage: scripts/demo.sh [OUT]   (default OUT: demo/, which is replaced)
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-demo}
cargo build --release -q --workspace --all-targets  # the same build as the tests
dice=target/release/dice
rm -rf "$out"
mkdir -p "$out"
"$dice" train --config configs/light.json --data data-fixtures/light-train --out "$out/run"
"$dice" predict --model "$out/run" data-fixtures/light-test -o "$out/covariances.csv"
echo
"$dice" eval --model "$out/run" --data data-fixtures/light-test --baseline constant,cello,oracle --fit-scale \
    --plots "$out/plots" | tee "$out/table.txt"
"$dice" plot-training "$out/run" --out "$out/plots/training.png"
# One line computed from the table: how dice compares with what a user has today.
"$dice" eval --model "$out/run" --data data-fixtures/light-test --baseline constant,cello,oracle --json > "$out/table.json"
python3 - "$out/table.json" <<'PY' | tee -a "$out/table.txt"
import json, sys
m = {r["method"]: r for r in json.load(open(sys.argv[1]))["methods"]}
d, c, k, o = m["dice"], m["constant"], m["cello"], m["oracle"]
gap = (d["ll"] - c["ll"]) / (o["ll"] - c["ll"])
side = lambda a, b: f"{abs(a - b):.2f} nats {'above' if a > b else 'below'}"
print(f"verdict: dice's mean LL is {side(d['ll'], c['ll'])} the constant covariance's and {side(d['ll'], k['ll'])} "
      f"CELLO's, closing {100 * gap:.0f} % of the constant-to-oracle gap; its KLD to the true covariance is "
      f"{d['kld'] / c['kld']:.2f} of the constant's and {d['kld'] / k['kld']:.2f} of CELLO's")
PY
