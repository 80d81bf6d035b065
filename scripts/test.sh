#!/usr/bin/env bash
# The whole test suite, as CI runs it (.ci/run): the lint gate, then every test.
#   1. rustfmt: the code is formatted (rustfmt.toml); the scripts, the studies' drivers
#      in experiments/ too, parse (bash -n, and Python's parser: no other shell or
#      Python lint is installed);
#   2. cargo test, linted by clippy as it compiles: unit, integration and doc tests
#      of every crate, the GPU path's included (crates/dice-cli/tests/wgpu.rs, on
#      lavapipe where no GPU is: scripts/ensure-vulkan.sh installs it); the benches
#      are built, not run;
#   3. the Python package: `pip install ./python` into a fresh venv, then its
#      pytest suite against the CLI (python/tests; needs PyPI for its test tools).
# Every step builds with the `ci` profile (Cargo.toml: release, less the crates only
# tests run) and the `wgpu` feature, so that they share one build: maturin's build of
# the Python package (with its `wgpu` feature) reuses all of step 2's crates, Burn
# included, because python/Cargo.toml unifies its features with the tests' (its "build
# sharing" list).
# The lint gate is clippy-driver as the workspace's compiler (RUSTC_WORKSPACE_WRAPPER,
# what `cargo clippy` itself sets, with `-D warnings` in CLIPPY_ARGS as `cargo clippy --
# -D warnings` passes it): it lints every workspace target while building it, so the
# lints cost no second, check-only build of the dependencies (`cargo clippy` was 5 of
# CI's 20 minutes). What this build does not compile is not linted: the one line behind
# dice-cli's `cuda` feature (crates/dice-cli/src/backend.rs).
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
export RUSTC_WORKSPACE_WRAPPER=clippy-driver CLIPPY_ARGS="-D__CLIPPY_HACKERY__warnings__CLIPPY_HACKERY__"
step "benches build" cargo test --profile ci --workspace --features "$tests_features" --benches --no-run
step "cargo test" cargo test --profile ci --workspace --features "$tests_features"
step "build sharing" python3 scripts/build-sharing.py ci "$tests_features" "$python_features" ||
    echo "warning: the Python package's build compiles the crates above again (python/Cargo.toml)" >&2
step "python package" python_package
step pytest env DICE_BIN="$target/ci/dice" DICE_EXPECT_BACKENDS=flex,wgpu "$venv/bin/python" -m pytest -q python/tests
echo "test.sh: all passed in $SECONDS s" >&2
