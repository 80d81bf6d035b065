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
