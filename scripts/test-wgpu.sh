#!/usr/bin/env bash
# The GPU path's tests (crates/dice-cli/tests/wgpu.rs): dice built with the `wgpu`
# feature trains, predicts and scores on a wgpu device as it does on flex. Without a
# GPU they run on lavapipe, Mesa's Vulkan driver on the CPU, installed here with apt
# where no Vulkan device is found (root, Debian or Ubuntu). If no Vulkan device can
# be had the script says so and fails: it never skips.
# The feature changes Burn's features, so this is a second build of the workspace
# (about 13 minutes on two cores, once; see docs/internals.md).
set -euo pipefail
cd "$(dirname "$0")/.."
# A Vulkan driver is installed when an ICD manifest is (the loader looks in these folders).
has_vulkan() { compgen -G '/usr/share/vulkan/icd.d/*.json' >/dev/null || compgen -G '/etc/vulkan/icd.d/*.json' >/dev/null; }
if ! has_vulkan; then
    if [[ $(id -u) -eq 0 ]] && command -v apt-get >/dev/null; then
        echo "no Vulkan driver: installing lavapipe (mesa-vulkan-drivers)"
        apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq mesa-vulkan-drivers >/dev/null
    fi
fi
if ! has_vulkan; then
    echo "error: no Vulkan driver, and lavapipe could not be installed (needs root and apt: apt-get install mesa-vulkan-drivers); the wgpu tests cannot run" >&2
    exit 1
fi
cargo clippy --release --workspace --all-targets --features dice-cli/wgpu -- -D warnings
cargo test --release --workspace --features dice-cli/wgpu --test wgpu
