#!/usr/bin/env bash
# The main job: the paper's simulation experiment (Sec. IV) at its scale, in about a
# minute after the build on two cores. Simulates 4000 training and 1000 test samples
# of the light sensor (the fixed seeds of experiments/light-sim/reproduce-sim.sh), trains
# configs/light.json, predicts the test set's covariances, prints the comparison with
# the constant, CELLO and oracle covariances and a one-line verdict computed from it.
# Usage: scripts/demo.sh [OUT]   (default OUT: demo/, which is replaced)
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-demo}
cargo build --release -q --workspace  # target/release/dice, as the README's Install builds it
dice=target/release/dice
rm -rf "$out"
mkdir -p "$out"
start=$(date +%s.%N)
"$dice" simulate light --out "$out/train" --n 4000 --seed 11
"$dice" simulate light --out "$out/test" --n 1000 --seed 12
"$dice" train --config configs/light.json --data "$out/train" --out "$out/run"
"$dice" predict --model "$out/run" "$out/test" -o "$out/covariances.csv"
echo
"$dice" eval --model "$out/run" --data "$out/test" --baseline constant,cello,oracle --fit-scale \
    --plots "$out/plots" | tee "$out/table.txt"
"$dice" eval --model "$out/run" --data "$out/test" --baseline constant,cello,oracle --json > "$out/table.json"
"$dice" plot-training "$out/run" --out "$out/plots/training.png"
end=$(date +%s.%N)
# One line computed from the table: how dice compares with what a user has today.
python3 - "$out/table.json" "$start" "$end" <<'PY' | tee -a "$out/table.txt"
import json, sys
m = {r["method"]: r for r in json.load(open(sys.argv[1]))["methods"]}
d, c, k, o = m["dice"], m["constant"], m["cello"], m["oracle"]
gap = (d["ll"] - c["ll"]) / (o["ll"] - c["ll"])
side = lambda a, b: f"{abs(a - b):.2f} nats {'above' if a > b else 'below'}"
print(f"verdict: dice's mean LL is {side(d['ll'], c['ll'])} the constant covariance's and {side(d['ll'], k['ll'])} "
      f"CELLO's, closing {100 * gap:.0f} % of the constant-to-oracle gap; its KLD to the true covariance is "
      f"{d['kld'] / c['kld']:.2f} of the constant's and {d['kld'] / k['kld']:.2f} of CELLO's")
print(f"(simulation, training, prediction and scoring took {float(sys.argv[3]) - float(sys.argv[2]):.0f} s after the build)")
PY
