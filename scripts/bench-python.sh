#!/usr/bin/env bash
# The Python module against the CLI on the same work: the paper's network (configs/paper.json,
# trained one epoch on the light fixture) predicting 256 frames of 640×480 PNG, read from
# paths (decode, greyscale, resize, network). Timed as whole processes, interleaved, the
# median of 7 each: `dice predict DIR` against `python -c 'dice.Model(run).predict(paths)'`
# (both open the run, decode and predict; the CLI also writes the CSV). Also the warm
# module's rate on the same paths and on a uint8 array at the input size (no decoding).
# Writes results/python-bench.txt.
# Usage: scripts/bench-python.sh [WORKDIR]   (default: runs/bench-python)
set -euo pipefail
cd "$(dirname "$0")/.."
work=${1:-runs/bench-python}
target="${CARGO_TARGET_DIR:-target}"
venv="$target/bench-python-venv"
cargo build --release -q --workspace
[[ -x "$venv/bin/python" ]] || python3 -m venv "$venv"
"$venv/bin/pip" install -q --disable-pip-version-check 'numpy==2.4.6' 'pillow==13.0.0' ./python
dice=$(realpath "$target/release/dice")
rm -rf "$work"
mkdir -p "$work/frames" results
sed 's/"epochs": *[0-9]*/"epochs": 1/' configs/paper.json > "$work/paper-1-epoch.json"
"$dice" train --config "$work/paper-1-epoch.json" --data data-fixtures/light-train --out "$work/run" > /dev/null
"$venv/bin/python" - "$work" "$dice" <<'PY' | tee results/python-bench.txt
import os, pathlib, statistics, subprocess, sys, time
import numpy as np
from PIL import Image
import dice

work, cli = pathlib.Path(sys.argv[1]), sys.argv[2]
run, folder, n = work / "run", work / "frames", 256
rng = np.random.default_rng(5)
for k in range(n):
    ramp = np.add.outer(np.arange(480), 2 * np.arange(640)) + 7 * k
    frame = (0.6 * (ramp % 255) + 0.4 * rng.integers(0, 255, (480, 640))).astype(np.uint8)
    Image.fromarray(frame).save(folder / f"{k:03}.png")
paths = sorted(str(p) for p in folder.glob("*.png"))
script = f"import dice; dice.Model({str(run)!r}).predict({paths!r})"

def wall(cmd):
    start = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - start

cli_times, py_times = [], []
for _ in range(7):
    cli_times.append(wall([cli, "predict", "--model", str(run), str(folder)]))
    py_times.append(wall([sys.executable, "-c", script]))
def timed(f):
    start = time.perf_counter()
    f()
    return time.perf_counter() - start

model = dice.Model(run)
model.predict(paths)
warm_paths = statistics.median([timed(lambda: model.predict(paths)) for _ in range(7)])
h, w = model.input_shape
array = np.stack([np.asarray(Image.open(p).resize((w, h), Image.BILINEAR)) for p in paths])
warm_array = statistics.median([timed(lambda: model.predict(array)) for _ in range(7)])
cli_rate, py_rate = n / statistics.median(cli_times), n / statistics.median(py_times)
cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), "unknown CPU")
print(f"machine: {os.cpu_count()} cores, {cpu}")
print(f"{n} PNG frames of 640x480, the paper's network (median of 7 interleaved runs each):")
print(f"  dice predict (a process: open the run, decode, predict, CSV)   {cli_rate:8.1f} frames/s")
print(f"  Python, a process: dice.Model(run).predict(paths)               {py_rate:8.1f} frames/s, {py_rate / cli_rate:.2f} of the CLI's")
print(f"  Python, a loaded model: predict(paths)                          {n / warm_paths:8.1f} frames/s")
print(f"  Python, a loaded model: predict(uint8 array at {h}x{w})          {n / warm_array:8.1f} frames/s")
PY
