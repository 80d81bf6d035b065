#!/usr/bin/env bash
# Regenerates data-fixtures/ with fixed seeds (the committed fixtures are this script's output).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q --workspace  # target/release/dice, as the README's Install builds it
dice=target/release/dice
rm -rf data-fixtures/light-train data-fixtures/light-test
"$dice" simulate light --out data-fixtures/light-train --n 400 --seed 1
"$dice" simulate light --out data-fixtures/light-test --n 200 --seed 2
# The map is the same for both sets (same --map-seed); keep one copy.
rm data-fixtures/light-test/map.png
