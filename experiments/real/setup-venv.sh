#!/usr/bin/env bash
# Makes the Python venv the scripts in experiments/real/ run in (numpy, OpenCV),
# and prints its python. VENV=DIR picks the folder (default target/real-venv).
set -euo pipefail
venv=${VENV:-target/real-venv}
[[ -x "$venv/bin/python" ]] || python3 -m venv "$venv" >&2
"$venv/bin/python" -c 'import numpy, cv2' 2>/dev/null ||
    "$venv/bin/pip" install -q --disable-pip-version-check \
        'numpy==2.4.6' 'opencv-python-headless==5.1.0.95' >&2
echo "$venv/bin/python"
