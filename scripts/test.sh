#!/usr/bin/env bash
# The whole test suite, as CI runs it (.ci/run): the lint gate, then every test.
#   1. rustfmt: the code is formatted (rustfmt.toml);
#   2. clippy: no warning on any target;
#   3. cargo test: unit, integration and doc tests of every crate;
#   4. the Python package: `pip install ./python` into a fresh venv, then its
#      pytest suite against the CLI (python/tests; needs PyPI for its test tools).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo fmt --all -- --check
cargo clippy --release --workspace --all-targets -- -D warnings
cargo test --release --workspace

target="${CARGO_TARGET_DIR:-target}"
venv="$target/pytest-venv"
rm -rf "$venv"
python3 -m venv "$venv"
"$venv/bin/pip" install --quiet --disable-pip-version-check -r python/requirements-test.txt ./python
DICE_BIN="$target/release/dice" "$venv/bin/python" -m pytest -q python/tests
