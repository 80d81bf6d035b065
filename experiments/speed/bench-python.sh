#!/usr/bin/env bash
# The Python module against the CLI on the same work: the paper's network (configs/paper.json,
# trained one epoch on the light fixture) predicting PNG frames of 640×480 read from paths
# (decode, greyscale, resize, network). The CLI's inference rate is its marginal rate,
# 256 / (t(512 frames) − t(256 frames)) over whole `dice predict DIR` processes, so that
# process start, loading the run and writing the CSV cancel; the module's is a loaded
# `dice.Model`'s `predict(paths)` on 256 frames. Both the median of 7, interleaved. Also
# whole processes (`python -c 'dice.Model(run).predict(paths)'` against `dice predict`),
# and a loaded model on a uint8 array at the input size (no decoding).
# Writes experiments/speed/results/python-bench.txt.
# Usage: experiments/speed/bench-python.sh [WORKDIR]   (default: runs/bench-python)
set -euo pipefail
cd "$(dirname "$0")/../.."
work=${1:-runs/bench-python}
target="${CARGO_TARGET_DIR:-target}"
venv="$target/bench-python-venv"
cargo build --release -q --workspace
[[ -x "$venv/bin/python" ]] || python3 -m venv "$venv"
"$venv/bin/pip" install -q --disable-pip-version-check 'numpy==2.4.6' 'pillow==13.0.0' ./python
dice=$(realpath "$target/release/dice")
rm -rf "$work"
mkdir -p "$work/frames" "$work/frames-512" experiments/speed/results
sed 's/"epochs": *[0-9]*/"epochs": 1/' configs/paper.json > "$work/paper-1-epoch.json"
"$dice" train --config "$work/paper-1-epoch.json" --data data-fixtures/light-train --out "$work/run" > /dev/null
"$venv/bin/python" - "$work" "$dice" <<'PY' | tee experiments/speed/results/python-bench.txt
import os, pathlib, statistics, subprocess, sys, time
import numpy as np
from PIL import Image
import dice

work, cli = pathlib.Path(sys.argv[1]), sys.argv[2]
run, folder, double, n = work / "run", work / "frames", work / "frames-512", 256
rng = np.random.default_rng(5)
for k in range(2 * n):
    ramp = np.add.outer(np.arange(480), 2 * np.arange(640)) + 7 * k
    frame = (0.6 * (ramp % 255) + 0.4 * rng.integers(0, 255, (480, 640))).astype(np.uint8)
    Image.fromarray(frame).save(double / f"{k:03}.png")
    if k < n:
        Image.fromarray(frame).save(folder / f"{k:03}.png")
paths = sorted(str(p) for p in folder.glob("*.png"))
script = f"import dice; dice.Model({str(run)!r}).predict({paths!r})"


def timed(f):
    start = time.perf_counter()
    f()
    return time.perf_counter() - start


def process(cmd):
    return timed(lambda: subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))


model = dice.Model(run)
model.predict(paths)
h, w = model.input_shape
array = np.stack([np.asarray(Image.open(p).resize((w, h), Image.BILINEAR)) for p in paths])
cli_256, cli_512, py_process, warm_paths, warm_array = [], [], [], [], []
for _ in range(7):
    cli_256.append(process([cli, "predict", "--model", str(run), str(folder)]))
    cli_512.append(process([cli, "predict", "--model", str(run), str(double)]))
    py_process.append(process([sys.executable, "-c", script]))
    warm_paths.append(timed(lambda: model.predict(paths)))
    warm_array.append(timed(lambda: model.predict(array)))
med = statistics.median
cli_marginal = n / (med(cli_512) - med(cli_256))
py_warm = n / med(warm_paths)
cli_rate, py_rate = n / med(cli_256), n / med(py_process)
cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), "unknown CPU")
print(f"machine: {os.cpu_count()} cores, {cpu}")
print(f"PNG frames of 640x480 read from paths, the paper's network (median of 7 interleaved runs each):")
print(f"  inference rate, CLI (marginal: 256 / (t(512) - t(256)))     {cli_marginal:8.1f} frames/s")
print(f"  inference rate, Python (a loaded dice.Model, predict(paths)) {py_warm:8.1f} frames/s, {py_warm / cli_marginal:.2f} of the CLI's")
print(f"  whole process, 256 frames: dice predict                      {cli_rate:8.1f} frames/s")
print(f"  whole process, 256 frames: python -c 'dice.Model(run).predict(paths)' {py_rate:8.1f} frames/s, {py_rate / cli_rate:.2f} of the CLI's")
print(f"    (the processes differ by {med(py_process) - med(cli_256):.2f} s, which includes the interpreter's start and imports)")
print(f"  a loaded model, predict(uint8 array at {h}x{w}, no decoding)   {n / med(warm_array):8.1f} frames/s")
PY
