#!/usr/bin/env bash
# The whole test suite, as CI runs it (.ci/run): the lint gate, then every test.
#   1. rustfmt: the code is formatted (rustfmt.toml);
#   2. clippy: no warning on any target;
#   3. cargo test: unit, integration and doc tests of every crate.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo fmt --all -- --check
cargo clippy --release --workspace --all-targets -- -D warnings
cargo test --release --workspace
