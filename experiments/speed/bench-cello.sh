#!/usr/bin/env bash
# CELLO query cost at 1k, 4k and 16k training samples (crates/dice-eval/benches/cello.rs);
# the output goes to experiments/speed/results/bench-cello.txt as well.
set -euo pipefail
cd "$(dirname "$0")/../.."
mkdir -p experiments/speed/results
{
    echo "machine: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ *//')"
    cargo bench -q --workspace --bench cello
} | tee experiments/speed/results/bench-cello.txt
