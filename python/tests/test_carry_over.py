"""The sequence model (`network.carry_over`) end to end on a simulated dynamic loop: what
`dice predict` writes (R_i and A_i) is what the Python module and ONNX Runtime give; `dice
eval`'s sequence LL and per-frame LL equal numpy's own conditional and marginal Gaussian
densities of the labels' errors under those A_i and R_i; and the loop closed with them is
GTSAM's optimum of the written carry-over graph."""

import csv
import json
import subprocess

import numpy as np
import onnxruntime
import pytest
from PIL import Image

import dice
from conftest import FIXTURES, dice as dice_cli, dice_binary, read_predict_csv, tiny_config
from test_g2o import read_tum_xy, solve_carry_over_graph
from test_model import assert_close

P = 3


@pytest.fixture(scope="module")
def carry_run(tmp_path_factory):
    """(data, run): a simulated dynamic loop of 150 frames and a tiny carry-over run on it."""
    tmp = tmp_path_factory.mktemp("carry")
    data, run = tmp / "vo", tmp / "run"
    dice_cli("simulate", "vo", "--out", data, "--scenario", "dynamic", "--n", "150", "--seed", "11")
    dice_cli("train", "--config", tiny_config(tmp, epochs=2, carry_over=True), "--data", data, "--out", run)
    return data, run


def predicted(data, run):
    """dice predict's CSV: frame names, R_i, A_i."""
    return predicted_frames(data, run, None)


def predicted_frames(data, run, frames):
    """dice predict's CSV of the samples `frames` (all for None): frame names, R_i, A_i."""
    text = dice_cli("predict", "--model", run, *(["--frames", frames] if frames else []), data)
    names, r, _ = read_predict_csv(text, P)
    rows = list(csv.DictReader(text.splitlines()))
    a = np.array([[[float(row[f"a_{j}_{k}"]) for k in range(P)] for j in range(P)] for row in rows])
    return names, r, a


def log_density(x, s):
    _, log_det = np.linalg.slogdet(s)
    return -0.5 * (len(x) * np.log(2 * np.pi) + log_det + x @ np.linalg.solve(s, x))


def test_predict_python_and_onnx_give_one_carry_over_stable_in_the_scaled_units(carry_run, light_run, tmp_path):
    data, run = carry_run
    names, r, a = predicted(data, run)
    # ‖S⁻¹ A S‖_∞ < 1: every row's absolute sum in the units the network works in.
    s = np.array(json.loads((run / "model.json").read_text())["error_scale"])
    scaled = a * s[None, None, :] / s[None, :, None]
    assert np.abs(scaled).sum(axis=2).max() < 1 and np.abs(a).max() > 1e-3
    model = dice.Model(run)
    assert model.carry_over and not dice.Model(light_run).carry_over
    got_r, got_a = model.predict([str(data / n) for n in names], carry_over=True)
    assert_close(got_r[1:], r[1:], rtol=1e-9)
    assert np.abs(got_a[1:] - a[1:]).max() <= 1e-9 * np.abs(a).max()
    # The first row starts the run: A = 0, and R the stationary covariance P = A P Aᵀ + Q of the
    # network's own (A, Q) for that frame, here summed to convergence.
    assert np.all(a[0] == 0)
    p_inf, term = got_r[0].copy(), got_r[0].copy()
    for _ in range(2000):
        term = got_a[0] @ term @ got_a[0].T
        p_inf += term
    assert_close(r[:1], p_inf[None], rtol=1e-9)
    # So does the first row after a gap in the samples predicted.
    gap, rg, ag = predicted_frames(data, run, "0..10,20..30")
    assert gap[10] == names[20] and np.all(ag[10] == 0) and np.abs(ag[11]).max() > 0
    assert_close(rg[11:], r[21:30], rtol=1e-9)
    with pytest.raises(dice.DiceError, match="sequence model"):
        dice.Model(light_run).predict([str(data / names[0])], carry_over=True)
    # ONNX Runtime on frames already at the network's input size (so that no resize differs).
    images = np.stack(
        [np.asarray(Image.open(data / n).convert("L").resize((64, 48), Image.BILINEAR)) for n in names[:40]]
    ).astype(np.float32) / 255
    want_r, want_a = model.predict(images, carry_over=True)
    path = tmp_path / "model.onnx"
    dice_cli("export", "--model", run, "--onnx", path)
    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    onnx_r, onnx_a = session.run(["covariance", "carry_over"], {"image": images[:, None]})
    assert_close(onnx_r.astype(np.float64), want_r, rtol=1e-5)
    assert np.abs(onnx_a - want_a).max() <= 1e-5 * np.abs(want_a).max()


def test_eval_scores_the_conditional_and_marginal_densities_numpy_computes(carry_run):
    data, run = carry_run
    names, r, a = predicted(data, run)
    rows = list(csv.DictReader(open(data / "labels.csv")))
    assert [row["frame"] for row in rows] == names
    e = np.array([[float(row[f"e{k}"]) for k in range(P)] for row in rows])
    # A run follows on where a sample's motion starts at the frame the one before ends at.
    follows = [i > 0 and rows[i]["previous"] == rows[i - 1]["frame"] for i in range(len(rows))]
    assert sum(follows) > 100
    sequence, marginal, m = [], [], None
    for i in range(len(rows)):
        if follows[i]:
            sequence.append(log_density(e[i] - a[i] @ e[i - 1], r[i]))
            m = a[i] @ m @ a[i].T + r[i]
        else:
            sequence.append(log_density(e[i], r[i]))
            m = r[i]
        marginal.append(log_density(e[i], m))
    report = json.loads(dice_cli("eval", "--model", run, "--data", data, "--json"))
    (row,) = [m for m in report["methods"] if m["method"] == "dice"]
    assert abs(row["sequence_ll"] - np.mean(sequence)) < 1e-6 * abs(np.mean(sequence))
    assert abs(row["ll"] - np.mean(marginal)) < 1e-6 * abs(np.mean(marginal))
    assert abs(np.mean(sequence) - np.mean(marginal)) > 1e-3


def test_predicts_csv_read_back_as_a_baseline_scores_as_the_model(carry_run, tmp_path):
    # The a_j_k columns are read with R: the file is the same sequence model, not independent errors.
    data, run = carry_run
    path = tmp_path / "pred.csv"
    path.write_text(dice_cli("predict", "--model", run, data))
    report = json.loads(dice_cli("eval", "--model", run, "--data", data, "--baseline", f"file:{path}", "--json"))
    scores = {m["method"]: m for m in report["methods"]}
    for key in ("ll", "sequence_ll"):
        want = scores["dice"][key]
        assert abs(scores[f"file:{path}"][key] - want) < 1e-9 * abs(want), key
    # And Eq. 17 closes the loop with its whitened residuals, as with the model's own.
    path.write_text(dice_cli("predict", "--model", run, data / "tum"))
    # (Asked for twice, both copies.)
    report = json.loads(dice_cli("trajectory", "--model", run, "--data", data / "tum", "--baseline",
                                 f"file:{path},file:{path}", "--json"))
    ape = {m["method"]: m["ape_mean"] for m in report["methods"]}
    copies = [m["ape_mean"] for m in report["methods"] if m["method"] == f"file:{path}"]
    assert len(copies) == 2 and ape["dice"] != ape["odometry"]
    assert all(abs(c - ape["dice"]) < 1e-9 * ape["dice"] for c in copies), (copies, ape["dice"])


def test_gtsam_solves_the_carry_over_networks_graph_to_dices_trajectory(carry_run, tmp_path):
    data, run = carry_run
    graphs, poses = tmp_path / "g2o", tmp_path / "poses"
    dice_cli("trajectory", "--model", run, "--data", data / "tum", "--g2o", graphs, "--out", poses)
    xy, start = solve_carry_over_graph(graphs / "dice.carry-over.txt")
    want = read_tum_xy(poses / "dice.txt")
    gap = np.hypot(*(xy - want).T).max()
    assert gap < 1e-4, f"GTSAM's optimum is {gap} m from dice's trajectory"
    assert np.hypot(*(start - want).T).max() > 1e-3


def refused(*args):
    """stderr of a dice command that must fail."""
    out = subprocess.run([str(dice_binary()), *map(str, args)], capture_output=True, text=True)
    assert out.returncode != 0, f"dice {' '.join(map(str, args))} succeeded"
    return out.stderr


def test_what_the_sequence_model_does_not_have_is_refused_by_name(carry_run, vo_run, tmp_path):
    data, run = carry_run
    # Methods that would mix its R, the covariance of e_i − A_i e_{i−1}, as a frame's own.
    assert "sequence model" in refused("predict", "--model", run, "--method", "dice+cramer-rao", data)
    assert "sequence model" in refused("eval", "--model", run, "--data", data, "--baseline", "dice+cramer-rao")
    assert "sequence model" in refused("export", "--model", run, "--method", "dice+cramer-rao", "--onnx", tmp_path / "m.onnx")
    assert not (tmp_path / "m.onnx").exists()
    # Fine-tuning keeps the pre-trained network, so a config that switches carry_over is refused.
    _, plain = vo_run
    message = refused("fine-tune", "--model", plain, "--config", tiny_config(tmp_path, carry_over=True), "--data", data,
                      "--out", tmp_path / "ft")
    assert "carry_over" in message and not (tmp_path / "ft").exists()


def test_training_on_rows_taken_to_follow_on_by_their_order_warns(carry_run, tmp_path):
    # The light fixture's labels.csv has no `previous` column: its independent scenes would make runs.
    config = tiny_config(tmp_path, carry_over=True)
    def train_stderr(data, out):
        done = subprocess.run([str(dice_binary()), "train", "--config", str(config), "--data", str(data), "--out", str(out)],
                              capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        return done.stderr
    assert "has no `previous` column" in train_stderr(FIXTURES / "light-test", tmp_path / "light")
    data, _ = carry_run
    assert "previous" not in train_stderr(data, tmp_path / "vo")
