#!/usr/bin/env python3
"""Which crates would maturin's build of the Python package compile that the tests'
build (scripts/test.sh step 3) has not? Compares cargo's two unit graphs (every crate
with its features and profile; `-Z unstable-options --unit-graph`, allowed on stable
by RUSTC_BOOTSTRAP=1; nothing is built). Only the package itself and its own
dependencies (pyo3, numpy) should be new. Anything else names a feature to add to the
"build sharing" list in python/Cargo.toml: without it maturin compiles that crate and
everything above it again (Burn's chain: minutes on two cores).

Usage: scripts/build-sharing.py PROFILE TESTS_FEATURES PYTHON_FEATURES   (as scripts/test.sh
builds them: `ci dice-cli/wgpu wgpu`; exit 1 if anything else is new)
"""
import json
import os
import subprocess
import sys

profile, tests_features, python_features = sys.argv[1:4]
OWN = ("dice-python", "pyo3", "pyo3-build-config", "pyo3-ffi", "pyo3-macros", "pyo3-macros-backend", "numpy", "target-lexicon")


def units(*args):
    out = subprocess.run(["cargo", *args, "--profile", profile, "-Z", "unstable-options", "--unit-graph"],
                         env={**os.environ, "RUSTC_BOOTSTRAP": "1"}, capture_output=True, text=True, check=True)
    return json.loads(out.stdout)["units"]


def key(u):
    return u["pkg_id"], u["target"]["name"], u["mode"], tuple(sorted(u["features"])), json.dumps(u["profile"], sort_keys=True)


def crate(u):
    return u["pkg_id"].split("#")[-1].split("@")[0]


tests = {key(u) for u in units("test", "--workspace", "--features", tests_features, "--no-run")}
python = units("rustc", "--manifest-path", "python/Cargo.toml", "--lib", "--features", python_features)
new = sorted({f"{crate(u)} {u['target']['name']} ({u['mode']}; features: {', '.join(sorted(u['features'])) or 'none'})"
              for u in python if key(u) not in tests and crate(u) not in OWN})
print(f"{len(python)} units in the Python package's build, "
      f"{sum(key(u) not in tests for u in python)} not in the tests' build")
for line in new:
    print("  not shared:", line)
sys.exit(1 if new else 0)
