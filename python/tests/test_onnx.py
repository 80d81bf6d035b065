"""`dice export --onnx` run by ONNX Runtime, the reference runtime, and checked by onnx's checker."""

import numpy as np
import onnx
import onnxruntime
from PIL import Image

from conftest import FIXTURES, dice as dice_cli, read_predict_csv
from test_model import assert_close


def test_onnx_runtime_gives_dice_predicts_covariances(light_run, tmp_path):
    path = tmp_path / "model.onnx"
    dice_cli("export", "--model", light_run, "--onnx", path)
    model = onnx.load(str(path))
    onnx.checker.check_model(model, full_check=True)
    assert max(o.version for o in model.opset_import if o.domain in ("", "ai.onnx")) >= 17

    data = FIXTURES / "light-test"
    names, want, _ = read_predict_csv(dice_cli("predict", "--model", light_run, data), 2)
    images = np.stack([np.asarray(Image.open(data / n)) for n in names]).astype(np.float32) / 255
    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    (covariance,) = session.run(["covariance"], {"image": images[:, None]})
    assert covariance.shape == (len(names), 2, 2) and covariance.dtype == np.float32
    assert_close(covariance.astype(np.float64), want, rtol=1e-5)
