#!/usr/bin/env bash
# The whole test suite, as CI runs it (.ci/run): the lint gate, then every test.
#   1. rustfmt: the code is formatted (rustfmt.toml); the scripts, the studies' drivers
#      in experiments/ too, parse (bash -n, and Python's parser: no other shell or
#      Python lint is installed);
#   2. clippy: no warning on any target, with the GPU backends' features (wgpu, cuda);
#   3. cargo test: unit, integration and doc tests of every crate, the GPU path's
#      included (crates/dice-cli/tests/wgpu.rs, on lavapipe where no GPU is:
#      scripts/ensure-vulkan.sh installs it);
#   4. the Python package: `pip install ./python` into a fresh venv, then its
#      pytest suite against the CLI (python/tests; needs PyPI for its test tools).
# Every step builds with the `ci` profile (Cargo.toml: release, less the crates only
# tests run) and the `wgpu` feature, so that they share one build: clippy shares its
# build scripts and proc macros with step 3, and maturin's build of the Python package
# (with its `wgpu` feature) reuses all of step 3's crates, Burn included, because
# python/Cargo.toml unifies its features with the tests' (its "build sharing" list).
# Burn's `cuda` builds cubecl-llvm, whose build script downloads an LLVM bundle
# unless DOCS_RS is set; clippy never links, so it needs no LLVM.
# Each step's time goes to stderr, for CI's log.
set -euo pipefail
cd "$(dirname "$0")/.."

step() {
    local name=$1 start=$SECONDS
    shift
    echo "==> $name" >&2
    local rc=0
    "$@" || rc=$?
    echo "<== $name: $((SECONDS - start)) s$([ $rc = 0 ] || echo ", failed ($rc)")" >&2
    return $rc
}

target="${CARGO_TARGET_DIR:-target}"
venv="$target/pytest-venv"
tests_features=dice-cli/wgpu python_features=wgpu
python_package() {
    # (step runs this as a condition, where set -e stops nothing: each line checks.)
    rm -rf "$venv" && python3 -m venv "$venv" || return 1
    MATURIN_PEP517_ARGS="--profile ci --features $python_features" "$venv/bin/pip" install --quiet --disable-pip-version-check \
        -r python/requirements-test.txt ./python
}

scripts_parse() {
    local f
    for f in scripts/*.sh experiments/*/*.sh .ci/run; do bash -n "$f" || return 1; done
    python3 -c 'import ast, sys; [ast.parse(open(f).read(), f) for f in sys.argv[1:]]' scripts/*.py experiments/*/*.py
}

step rustfmt cargo fmt --all -- --check
step "scripts parse" scripts_parse
step vulkan bash scripts/ensure-vulkan.sh
step clippy env DOCS_RS=1 cargo clippy --profile ci --workspace --all-targets \
    --features "$tests_features,dice-cli/cuda,dice-python/$python_features" -- -D warnings
step "cargo test" cargo test --profile ci --workspace --features "$tests_features"
step "build sharing" python3 scripts/build-sharing.py ci "$tests_features" "$python_features" ||
    echo "warning: the Python package's build compiles the crates above again (python/Cargo.toml)" >&2
step "python package" python_package
step pytest env DICE_BIN="$target/ci/dice" DICE_EXPECT_BACKENDS=flex,wgpu "$venv/bin/python" -m pytest -q python/tests
echo "test.sh: all passed in $SECONDS s" >&2
