"""`dice export --onnx` run by ONNX Runtime, the reference runtime, and checked by onnx's checker."""

import csv
import hashlib
import json
import shutil

import numpy as np
import onnx
import pytest
import onnxruntime
from PIL import Image

import dice
from conftest import FIXTURES, dice as dice_cli, read_bounds, read_predict_csv, read_shifts
from test_model import assert_close


DATA = FIXTURES / "light-test"


def onnx_runtime_covariances(run, tmp_path, names):
    """`dice export --onnx` of RUN, checked by onnx's full checker, run by ONNX Runtime on NAMES."""
    path = tmp_path / "model.onnx"
    dice_cli("export", "--model", run, "--onnx", path)
    model = onnx.load(str(path))
    onnx.checker.check_model(model, full_check=True)
    assert max(o.version for o in model.opset_import if o.domain in ("", "ai.onnx")) >= 17
    images = np.stack([np.asarray(Image.open(DATA / n)) for n in names]).astype(np.float32) / 255
    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    (covariance,) = session.run(["covariance"], {"image": images[:, None]})
    assert covariance.shape == (len(names), 2, 2) and covariance.dtype == np.float32
    return covariance.astype(np.float64)


def test_onnx_runtime_gives_dice_predicts_covariances(light_run, tmp_path):
    names, want, _ = read_predict_csv(dice_cli("predict", "--model", light_run, DATA), 2)
    assert_close(onnx_runtime_covariances(light_run, tmp_path, names), want, rtol=1e-5)


@pytest.mark.parametrize("ceiling_map, root", [("clip", 2), ("sqrt", 4)])
def test_a_variance_ceiling_is_d_r_d_in_dice_and_in_onnx_runtime(light_run, tmp_path, ceiling_map, root):
    # A ceiling c at the median of each variance, so that about half the frames are
    # above it: D_kk = min(1, c_k / R_kk)^(1/root), computed here from the free R.
    names, free, _ = read_predict_csv(dice_cli("predict", "--model", light_run, DATA), 2)
    run = tmp_path / "run"
    shutil.copytree(light_run, run)
    meta = json.loads((run / "model.json").read_text())
    ceiling = np.median(np.diagonal(free, axis1=1, axis2=2), axis=0)
    meta["variance_ceiling"], meta["variance_ceiling_map"] = ceiling.tolist(), ceiling_map
    text = json.dumps(meta).encode()
    (run / "model.json").write_bytes(text)
    manifest = json.loads((run / "manifest.json").read_text())  # the run's record of its files
    manifest["files"]["model.json"] = [hashlib.sha256(text).hexdigest(), len(text)]
    (run / "manifest.json").write_text(json.dumps(manifest))
    d = np.minimum(1.0, ceiling / np.diagonal(free, axis1=1, axis2=2)) ** (1 / root)
    want = d[:, :, None] * free * d[:, None, :]
    assert (d < 1).any() and (d == 1).any()
    _, got, _ = read_predict_csv(dice_cli("predict", "--model", run, DATA), 2)
    assert_close(got, want, rtol=1e-9)
    assert_close(onnx_runtime_covariances(run, tmp_path, names), want, rtol=1e-5)


def test_the_bound_graph_is_dice_cramer_rao_in_onnx_runtime(vo_run, tmp_path):
    # `export --method dice+cramer-rao`: a second input, each frame's bound B, and the output ½(R + c·B),
    # with R what dice.Model predicts for the same frames and c the run's fitted factor.
    data, run = vo_run
    path = tmp_path / "mixture.onnx"
    dice_cli("export", "--model", run, "--onnx", path, "--method", "dice+cramer-rao")
    model = onnx.load(str(path))
    onnx.checker.check_model(model, full_check=True)
    c = json.loads((run / "cramer-rao.json").read_text())["scale"]
    meta = {p.key: p.value for p in model.metadata_props}
    assert float(meta["cramer_rao_factor"]) == pytest.approx(c, rel=1e-12)
    assert meta["method"] == "dice+cramer-rao"
    names = [row["frame"] for row in csv.DictReader(open(data / "cramer-rao.csv"))]
    net = dice.Model(run)
    h, w = net.input_shape
    # Frames at the input size, so that the graph and the networks see the same pixels.
    images = np.stack([np.asarray(Image.open(data / n).resize((w, h), Image.BILINEAR)) for n in names])
    images = images.astype(np.float32) / 255
    bounds = read_bounds(data / "cramer-rao.csv", names)
    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    (mixed,) = session.run(["covariance"], {"image": images[:, None], "cramer_rao": bounds.astype(np.float32)})
    assert mixed.shape == (len(names), 3, 3)
    network = net.predict(images)
    want = 0.5 * (network + c * bounds)
    assert_close(mixed.astype(np.float64), want, rtol=1e-5)
    # The bound is not a no-op here: the mixture differs from R alone by far more than the tolerance.
    assert np.abs(want - network).max() > 1e-3 * np.abs(want).max()
    # `export --method dice+cramer-rao+shift`: one more input, each frame's robust shift δ, and the
    # headline ½(R + c·B) + δδᵀ, δ from the data set's robust-shift.csv.
    path = tmp_path / "headline.onnx"
    dice_cli("export", "--model", run, "--onnx", path, "--method", "dice+cramer-rao+shift")
    model = onnx.load(str(path))
    onnx.checker.check_model(model, full_check=True)
    assert {p.key: p.value for p in model.metadata_props}["robust_shift"] == "true"
    shifts = read_shifts(data / "robust-shift.csv", names)
    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    inputs = {"image": images[:, None], "cramer_rao": bounds.astype(np.float32), "robust_shift": shifts.astype(np.float32)}
    (headline,) = session.run(["covariance"], inputs)
    outer = np.einsum("ni,nj->nij", shifts, shifts)
    assert_close(headline.astype(np.float64), want + outer, rtol=1e-5)
    assert (np.einsum("nii->ni", outer) / np.einsum("nii->ni", want)).max() > 1e-3
