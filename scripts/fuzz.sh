#!/usr/bin/env bash
# The readers' property tests with many more inputs than CI's (default here: 20000
# per property). Usage: scripts/fuzz.sh [CASES]
set -euo pipefail
cd "$(dirname "$0")/.."
cases=${1:-20000}
PROPTEST_CASES=$cases cargo test --release --workspace --test hostile
PROPTEST_CASES=$cases cargo test --release --workspace --lib -- reader_never_panics
echo "tried $cases inputs per property; a panic would have failed the run"
