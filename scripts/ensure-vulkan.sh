#!/usr/bin/env bash
# A Vulkan device for the GPU path's tests (crates/dice-cli/tests/wgpu.rs), which
# scripts/test.sh runs: where no Vulkan driver is installed, lavapipe (Mesa's Vulkan
# device on the CPU, Debian's mesa-vulkan-drivers) is installed with apt (root,
# Debian or Ubuntu). If no Vulkan driver can be had this says so and fails: the
# tests never skip.
set -euo pipefail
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
