"""`dice export --onnx` run by ONNX Runtime, the reference runtime, and checked by onnx's checker."""

import hashlib
import json
import shutil

import numpy as np
import onnx
import pytest
import onnxruntime
from PIL import Image

from conftest import FIXTURES, dice as dice_cli, read_predict_csv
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
