#!/usr/bin/env bash
# The readers' property tests with more inputs than CI's 16000 (default here: 100000
# per property). Usage: scripts/fuzz.sh [CASES]
set -euo pipefail
cd "$(dirname "$0")/.."
cases=${1:-100000}
PROPTEST_CASES=$cases cargo test --release --workspace --test hostile
PROPTEST_CASES=$cases cargo test --release --workspace --lib -- reader_never_panics
echo "tried $cases inputs per property; a panic would have failed the run"
