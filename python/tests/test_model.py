"""dice.Model against the CLI: the same covariances from arrays and from paths."""

import json
import os
import pathlib
import shutil

import numpy as np
import pytest
from PIL import Image

import dice
from conftest import FIXTURES, dice as dice_cli, read_bounds, read_predict_csv, read_shifts, tiny_config

LIGHT = FIXTURES / "light-test"


def frames_and_cli(run, data=LIGHT, *extra):
    names, covs, phi = read_predict_csv(dice_cli("predict", "--model", run, *extra, data), 2)
    return [data / n for n in names], covs, phi


def assert_close(got, want, rtol=1e-6):
    """Each entry within rtol of √(R_ii R_jj), the scale of its row and column."""
    scale = np.sqrt(np.einsum("nii->ni", want))
    gap = np.abs(got - want) / (scale[:, :, None] * scale[:, None, :])
    assert gap.max() <= rtol, f"largest relative gap {gap.max()}"


def test_properties(light_run):
    model = dice.Model(light_run)
    assert (model.p, model.input_shape, model.input_frames) == (2, (48, 64), 1)
    assert pathlib.Path(model.path) == light_run


def test_paths_arrays_and_floats_give_dice_predicts_covariances(light_run):
    model = dice.Model(light_run)
    paths, want, _ = frames_and_cli(light_run)
    from_paths = model.predict([str(p) for p in paths])
    assert from_paths.shape == (len(paths), 2, 2) and from_paths.dtype == np.float64
    assert_close(from_paths, want)
    # Decoded here by Pillow, an independent PNG reader.
    grey = np.stack([np.asarray(Image.open(p)) for p in paths])
    assert grey.dtype == np.uint8 and grey.shape == (len(paths), 48, 64)
    assert_close(model.predict(grey), want)
    assert_close(model.predict((grey / np.float32(255)).astype(np.float32)), want)
    assert_close(model.predict(grey / 255.0), want)
    # pathlib paths and a small batch size give the same.
    assert_close(model.predict(paths, batch_size=7), want)


def test_frames_of_another_size_are_resized_as_the_cli_resizes_them(light_run, tmp_path):
    model = dice.Model(light_run)
    paths = sorted((LIGHT / "frames").glob("*.png"))[:40]
    big = np.stack([np.asarray(Image.open(p).resize((100, 70), Image.NEAREST)) for p in paths])
    folder = tmp_path / "big"
    folder.mkdir()
    for k, frame in enumerate(big):
        Image.fromarray(frame).save(folder / f"{k:03}.png")
    _, want, _ = read_predict_csv(dice_cli("predict", "--model", light_run, folder), 2)
    assert_close(model.predict(big), want)
    # And they differ from the unresized frames' covariances (the resize is not a no-op).
    small = np.stack([np.asarray(Image.open(p)) for p in paths])
    assert np.abs(model.predict(small) - want).max() > 0


def test_the_guard_gives_the_guarded_covariances_and_the_familiarity(light_run):
    model = dice.Model(light_run)
    paths, want, phi = frames_and_cli(light_run, LIGHT, "--guard")
    covs, familiarity = model.predict([str(p) for p in paths], guard=True)
    assert_close(covs, want)
    np.testing.assert_allclose(familiarity, phi, rtol=1e-9, atol=1e-12)


def test_a_corrupt_or_missing_run_raises_the_clis_message(light_run, tmp_path):
    broken = tmp_path / "broken"
    shutil.copytree(light_run, broken)
    (broken / "model.json").write_text("{")
    with pytest.raises(dice.DiceError, match="model.json"):
        dice.Model(broken)
    with pytest.raises(dice.DiceError, match="no-such-run"):
        dice.Model(tmp_path / "no-such-run")


def test_bad_frames_raise(light_run, tmp_path):
    model = dice.Model(light_run)
    with pytest.raises(dice.DiceError, match="3-dimensional array of int16"):
        model.predict(np.zeros((2, 48, 64), dtype=np.int16))
    with pytest.raises(dice.DiceError, match="2-dimensional array of uint8"):
        model.predict(np.zeros((48, 64), dtype=np.uint8))
    with pytest.raises(dice.DiceError, match=r"\[0, 1\]"):
        model.predict(np.full((1, 48, 64), 2.0, dtype=np.float32))
    with pytest.raises(dice.DiceError, match="missing.png"):
        model.predict([str(tmp_path / "missing.png")])
    with pytest.raises(dice.DiceError, match="previous="):
        model.predict(np.zeros((1, 48, 64), dtype=np.uint8), previous=np.zeros((1, 48, 64), dtype=np.uint8))


def test_the_module_has_the_backends_it_was_built_with(light_run):
    # scripts/test.sh builds with the `wgpu` feature and says so in DICE_EXPECT_BACKENDS,
    # so that the GPU test below cannot skip there unnoticed.
    expected = os.environ.get("DICE_EXPECT_BACKENDS")
    assert dice.backends[0] == "flex" and (expected is None or dice.backends == expected.split(","))
    with pytest.raises(dice.DiceError, match=r'backend "tpu" is not built into this module; it has: flex'):
        dice.Model(light_run, backend="tpu")


@pytest.mark.skipif("wgpu" not in dice.backends, reason="built without the cargo feature `wgpu`")
def test_wgpu_predicts_what_flex_predicts(light_run):
    # On lavapipe (Mesa's Vulkan on the CPU) where there is no GPU: scripts/ensure-vulkan.sh.
    paths, want, _ = frames_and_cli(light_run)
    gpu = dice.Model(light_run, backend="wgpu")
    assert_close(gpu.predict(paths), want, rtol=1e-5)
    covs, phi = gpu.predict(paths, guard=True)
    _, want_guarded, want_phi = frames_and_cli(light_run, LIGHT, "--guard")
    assert_close(covs, want_guarded, rtol=1e-5)
    # φ = threshold / d, d a frame's distance to its nearest training features: float32
    # differences between the two forward passes move d by about 1e-4 of the threshold
    # (6e-5 measured), so compare 1/φ, on which the guard's weight clamp(1/φ − 1, 0, 1) moves.
    np.testing.assert_allclose(1 / phi, 1 / want_phi, rtol=0, atol=1e-3)


def test_the_odometrys_bound_mixes_in_as_dice_predict_method_dice_cramer_rao_does(light_run, vo_run):
    data, run = vo_run
    networks = dice.Model(run)
    model = dice.Model(run, method="dice+cramer-rao")
    assert (networks.method, model.method) == ("dice", "dice+cramer-rao")
    names, cli, _ = read_predict_csv(dice_cli("predict", "--model", run, "--method", "dice+cramer-rao", data), 3)
    bounds = read_bounds(data / "cramer-rao.csv", names)
    paths = [str(data / n) for n in names]
    mixed = model.predict(paths, cramer_rao=bounds)
    # ½(R + c·B), with the factor c the run stores and R the networks' own prediction.
    c = json.loads((run / "cramer-rao.json").read_text())["scale"]
    want = 0.5 * (networks.predict(paths) + c * bounds)
    assert_close(mixed, want)
    assert_close(mixed, cli)
    # The bound is not a no-op here: the mixture differs from R alone by far more than the tolerance.
    assert np.abs(mixed - networks.predict(paths)).max() > 1e-3 * np.abs(mixed).max()
    # Exactly what the method takes.
    with pytest.raises(dice.DiceError, match="mixes in each frame's Cramér–Rao bound"):
        model.predict(paths)
    with pytest.raises(dice.DiceError, match="the method dice takes no bound"):
        networks.predict(paths, cramer_rao=bounds)
    with pytest.raises(dice.DiceError, match="unknown method `bound`"):
        dice.Model(run, method="bound")
    with pytest.raises(dice.DiceError, match=r"cramer_rao is 199×3×3: expected 200×3×3"):
        model.predict(paths, cramer_rao=bounds[1:])
    bad = bounds.copy()
    bad[4] = -bad[4]
    with pytest.raises(dice.DiceError, match=r"cramer_rao\[4\] is not a symmetric positive definite"):
        model.predict(paths, cramer_rao=bad)
    with pytest.raises(dice.DiceError, match="give one"):
        model.predict(paths, guard=True, cramer_rao=bounds)
    with pytest.raises(dice.DiceError, match="takes no robust shift"):
        networks.predict(paths, guard=True, robust_shift=np.zeros((len(paths), 3)))
    # A run trained without bounds has no factor to scale them by.
    with pytest.raises(dice.DiceError, match="no cramer-rao.json"):
        dice.Model(light_run, method="dice+cramer-rao")


def test_the_robust_shift_adds_as_dice_predict_method_dice_cramer_rao_shift_does(vo_run):
    data, run = vo_run
    model = dice.Model(run, method="dice+cramer-rao+shift")
    cli_args = ("predict", "--model", run, "--method", "dice+cramer-rao+shift", data)
    names, cli, _ = read_predict_csv(dice_cli(*cli_args), 3)
    bounds = read_bounds(data / "cramer-rao.csv", names)
    shifts = read_shifts(data / "robust-shift.csv", names)
    paths = [str(data / n) for n in names]
    r = dice.Model(run).predict(paths)
    outer = np.einsum("ni,nj->nij", shifts, shifts)
    # The headline method dice+cramer-rao+shift, ½(R + c·B) + δδᵀ, from the files by numpy.
    c = json.loads((run / "cramer-rao.json").read_text())["scale"]
    headline = model.predict(paths, cramer_rao=bounds, robust_shift=shifts)
    assert_close(headline, 0.5 * (r + c * bounds) + outer)
    assert_close(headline, cli)
    # The shift is not a no-op here: on some frame δδᵀ is far above the tolerance of R.
    assert (np.einsum("nii->ni", outer) / np.einsum("nii->ni", r)).max() > 1e-3
    with pytest.raises(dice.DiceError, match="adds each frame's δδᵀ"):
        model.predict(paths, cramer_rao=bounds)
    with pytest.raises(dice.DiceError, match=r"robust_shift is 200×2: expected 200×3"):
        model.predict(paths, cramer_rao=bounds, robust_shift=shifts[:, :2])
    bad = shifts.copy()
    bad[7, 1] = np.nan
    with pytest.raises(dice.DiceError, match=r"robust_shift\[7\] is not finite"):
        model.predict(paths, cramer_rao=bounds, robust_shift=bad)
    with pytest.raises(dice.DiceError, match="robust_shift: expected a float64 numpy array 200×3"):
        model.predict(paths, cramer_rao=bounds, robust_shift=shifts.astype(np.float32))


def test_a_run_trained_on_the_rest_mixes_c_rest_and_needs_the_shifts(vo_run, tmp_path):
    data, _ = vo_run
    cfg = json.loads(tiny_config(tmp_path).read_text())
    path = tmp_path / "rest.json"
    path.write_text(json.dumps({**cfg, "target": "error_less_shift"}))
    run = tmp_path / "run"
    dice_cli("train", "--config", path, "--data", data, "--out", run)
    model = dice.Model(run)
    assert model.target == "error_less_shift"
    assert model.method == "dice"
    cli_args = ("predict", "--model", run, "--method", "dice+cramer-rao+shift", data)
    names, cli, _ = read_predict_csv(dice_cli(*cli_args), 3)
    bounds = read_bounds(data / "cramer-rao.csv", names)
    shifts = read_shifts(data / "robust-shift.csv", names)
    paths = [str(data / n) for n in names]
    outer = np.einsum("ni,nj->nij", shifts, shifts)
    # The method dice of such a run is R + δδᵀ; less δδᵀ it is R, the networks' covariance
    # of e − δ; the mixture takes c_rest.
    r = model.predict(paths, robust_shift=shifts) - outer
    c_rest = json.loads((run / "cramer-rao-rest.json").read_text())["scale"]
    c = json.loads((run / "cramer-rao.json").read_text())["scale"]
    assert c_rest < c
    headline = dice.Model(run, method="dice+cramer-rao+shift").predict(paths, cramer_rao=bounds, robust_shift=shifts)
    assert_close(headline, 0.5 * (r + c_rest * bounds) + outer, rtol=1e-5)
    assert_close(headline, cli)
    with pytest.raises(dice.DiceError, match="error_less_shift"):
        model.predict(paths)
    with pytest.raises(dice.DiceError, match="error_less_shift"):
        dice.Model(run, method="dice+cramer-rao")
