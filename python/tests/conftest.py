"""Shared fixtures: the dice binary, and runs it trains once per session."""

import csv
import io
import json
import os
import pathlib
import subprocess

import numpy as np
import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]
FIXTURES = REPO / "data-fixtures"


def dice_binary() -> pathlib.Path:
    """DICE_BIN, or the release binary of the workspace's target directory."""
    if "DICE_BIN" in os.environ:
        return pathlib.Path(os.environ["DICE_BIN"])
    target = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
    return target / "release" / "dice"


def dice(*args) -> str:
    """Runs the dice CLI; returns its stdout, failing the test with its stderr."""
    out = subprocess.run([str(dice_binary()), *map(str, args)], capture_output=True, text=True)
    assert out.returncode == 0, f"dice {' '.join(map(str, args))}:\n{out.stderr}"
    return out.stdout


def read_predict_csv(text: str, p: int):
    """`dice predict`'s CSV as (frame names, N×p×p covariances, familiarity or None)."""
    rows = list(csv.DictReader(io.StringIO(text)))
    covs = np.zeros((len(rows), p, p))
    for n, row in enumerate(rows):
        for i in range(p):
            for j in range(i, p):
                covs[n, i, j] = covs[n, j, i] = float(row[f"cov_{i}_{j}"])
    phi = np.array([float(r["familiarity"]) for r in rows]) if rows and "familiarity" in rows[0] else None
    return [r["frame"] for r in rows], covs, phi


def tiny_config(directory: pathlib.Path, epochs: int = 1, **network) -> pathlib.Path:
    cfg = {
        "network": {"conv_channels": [4], "hidden": 16, "dropout": 0.1, "log_variance_range": [-20.0, 20.0], **network},
        "optimizer": {"kind": "adam", "learning_rate": 0.003},
        "batch_size": 64,
        "epochs": epochs,
        "validation_fraction": 0.2,
        "seed": 3,
    }
    path = directory / "tiny.json"
    path.write_text(json.dumps(cfg))
    return path


@pytest.fixture(scope="session")
def light_run(tmp_path_factory) -> pathlib.Path:
    """A tiny run trained on the light fixture (p = 2, 48×64 frames)."""
    tmp = tmp_path_factory.mktemp("light")
    run = tmp / "run"
    dice("train", "--config", tiny_config(tmp), "--data", FIXTURES / "light-test", "--out", run)
    return run


@pytest.fixture(scope="session")
def vo_run(tmp_path_factory):
    """(data, run): a simulated visual odometry with its Cramér–Rao bounds (p = 3, 320×240
    frames) and a tiny run trained on it, which fits the bound's factor."""
    tmp = tmp_path_factory.mktemp("vo")
    data, run = tmp / "vo", tmp / "run"
    dice("simulate", "vo", "--out", data, "--scenario", "dynamic", "--n", "200", "--seed", "11")
    dice("train", "--config", tiny_config(tmp), "--data", data, "--out", run)
    return data, run


def read_bounds(path, frames):
    """cramer-rao.csv's covariances (upper triangles) for `frames`, as an N×3×3 array."""
    rows = {r["frame"]: r for r in csv.DictReader(open(path))}
    bounds = np.zeros((len(frames), 3, 3))
    for n, f in enumerate(frames):
        for i in range(3):
            for j in range(i, 3):
                bounds[n, i, j] = bounds[n, j, i] = float(rows[f][f"cov_{i}_{j}"])
    return bounds


def read_shifts(path, frames):
    """robust-shift.csv's δ = z − z_robust for `frames`, as an N×3 array."""
    rows = {r["frame"]: r for r in csv.DictReader(open(path))}
    return np.array([[float(rows[f][f"d{k}"]) for k in range(3)] for f in frames])
