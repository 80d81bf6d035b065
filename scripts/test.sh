#!/usr/bin/env bash
# The whole test suite, as CI runs it (.ci/run): the lint gate, then every test.
#   1. rustfmt: the code is formatted (rustfmt.toml);
#   2. clippy: no warning on any target, with the GPU backends' features (wgpu, cuda);
#   3. cargo test: unit, integration and doc tests of every crate, the GPU path's
#      included (crates/dice-cli/tests/wgpu.rs, on lavapipe where no GPU is:
#      scripts/ensure-vulkan.sh installs it);
#   4. the Python package: `pip install ./python` into a fresh venv, then its
#      pytest suite against the CLI (python/tests; needs PyPI for its test tools).
# Step 3 builds with the `wgpu` feature: a feature changes Burn's features for the
# whole workspace, so building with it everywhere is one Burn build, not two. It
# builds with the `ci` profile (Cargo.toml: release, less the crates only tests run),
# and step 4 builds the Python package with the same profile, so that maturin reuses
# that build's crates; it compiles Burn once more, without the wgpu feature (sharing
# that part too would need every feature of Burn's GPU crates unified in
# python/Cargo.toml).
# Burn's `cuda` builds cubecl-llvm, whose build script downloads an LLVM bundle
# unless DOCS_RS is set; clippy never links, so it needs no LLVM.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo fmt --all -- --check
bash scripts/ensure-vulkan.sh
DOCS_RS=1 cargo clippy --release --workspace --all-targets --features dice-cli/wgpu,dice-cli/cuda -- -D warnings
cargo test --profile ci --workspace --features dice-cli/wgpu

target="${CARGO_TARGET_DIR:-target}"
venv="$target/pytest-venv"
rm -rf "$venv"
python3 -m venv "$venv"
MATURIN_PEP517_ARGS="--profile ci" "$venv/bin/pip" install --quiet --disable-pip-version-check -r python/requirements-test.txt ./python
DICE_BIN="$target/ci/dice" "$venv/bin/python" -m pytest -q python/tests
