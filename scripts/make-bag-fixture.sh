#!/usr/bin/env bash
# Regenerates data-fixtures/ros2-bag with an independent ROS 2 bag writer (rosbags,
# pure Python, in a venv of its own): see scripts/make-bag-fixture.py.
set -euo pipefail
cd "$(dirname "$0")/.."
venv=${VENV:-target/bag-fixture-venv}
[[ -x "$venv/bin/python" ]] || python3 -m venv "$venv"
"$venv/bin/pip" install -q 'rosbags==0.11.9' 'numpy>=1.26'
"$venv/bin/python" scripts/make-bag-fixture.py data-fixtures/ros2-bag
