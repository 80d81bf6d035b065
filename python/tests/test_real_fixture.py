"""The real-data fixture (data-fixtures/kitti00-16: KITTI 00's first 16 frames, reduced,
with a real monocular odometry's estimate, bound and shift) read as a user's recording.

Its labels against an independent computation from the two trajectories (the planar
recipe of experiments/real/README.md: each motion in camera a's level axes, the world's
up being KITTI's −y), and the whole path of the README on it: `train` on the first 10
motions, `eval` of the last 5 (the constant's LL against a dense Gaussian density of
its own constant.json), `predict` (a positive definite row per motion), and
`trajectory --g2o` (Eq. 17 converged, a graph of every pose); and the carry-over model
of errors in runs (`constant+ar1`, issue 47): its fit and its sequence LL against a
least-squares fit and conditional densities computed here, and its loop closure (Eq. 17
with whitened residuals) against a dense Gauss–Newton solve here.
"""

import csv
import io
import json
import math

import numpy as np

from conftest import FIXTURES, dice, read_predict_csv, tiny_config

SEQUENCE = FIXTURES / "kitti00-16"


def kitti_poses(path):
    """KITTI's 12 numbers a line as 4×4 world-from-camera matrices."""
    poses = []
    for line in open(path):
        pose = np.eye(4)
        pose[:3, :] = np.array([float(v) for v in line.split()]).reshape(3, 4)
        poses.append(pose)
    return poses


def planar_motion(a, b, up_world=np.array([0.0, -1.0, 0.0])):
    """(forward, left, yaw) of the motion from pose a to pose b in camera a's level axes:
    u = camera a's view of the world's up, f = its optical axis made level, l = u × f,
    h = camera b's optical axis in camera a's axes."""
    motion = np.linalg.inv(a) @ b
    u = a[:3, :3].T @ up_world
    u /= np.linalg.norm(u)
    f = np.array([0.0, 0.0, 1.0]) - u[2] * u
    f /= np.linalg.norm(f)
    l = np.cross(u, f)
    t, h = motion[:3, 3], motion[:3, 2]
    return np.array([t @ f, t @ l, math.atan2(h @ l, h @ f)])


def labels_of(text):
    rows = list(csv.DictReader(io.StringIO(text)))
    return [r["frame"] for r in rows], np.array([[float(r[f"e{k}"]) for k in range(3)] for r in rows])


def test_labels_are_the_planar_difference_of_the_two_trajectories():
    frames, e = labels_of(dice("labels", "--data", SEQUENCE))
    truth, estimate = kitti_poses(SEQUENCE / "poses.txt"), kitti_poses(SEQUENCE / "estimate.txt")
    assert frames == [f"image_0/{k:06d}.png" for k in range(1, 16)]
    want = []
    for k in range(1, 16):
        d = planar_motion(estimate[k - 1], estimate[k]) - planar_motion(truth[k - 1], truth[k])
        d[2] = (d[2] + math.pi) % (2 * math.pi) - math.pi
        want.append(d)
    want = np.array(want)
    # poses.txt holds 7 significant digits: its rotations are orthonormal to about 1e-7,
    # which dice (a rotation's nearest quaternion) and this computation (the matrix as
    # written) take up differently: 8e-8 here, against labels of up to 0.044.
    np.testing.assert_allclose(e, want, rtol=0, atol=5e-7)
    assert np.abs(want).max() > 1e-4, "the labels are not all zero: the comparison can fail"


def test_the_whole_path_runs_on_real_frames(tmp_path):
    run, predicted, graphs = tmp_path / "run", tmp_path / "covariances.csv", tmp_path / "g2o"
    config = tiny_config(tmp_path, epochs=3)
    dice("train", "--config", config, "--data", SEQUENCE, "--frames", "0..10", "--out", run)
    report = json.loads(
        dice("eval", "--model", run, "--data", SEQUENCE, "--frames", "10..15", "--baseline", "constant,cello", "--json")
    )
    scores = {m["method"]: m for m in report["methods"]}
    assert {"dice", "constant", "cello"} <= scores.keys()
    assert all(m["n"] == 5 and math.isfinite(m["ll"]) for m in scores.values())
    # The constant's LL, a dense Gaussian log-density of the held errors under C.
    _, e = labels_of(dice("labels", "--data", SEQUENCE, "--frames", "10..15"))
    upper = json.loads((run / "constant.json").read_text())["cov"]
    c = np.zeros((3, 3))
    c[np.triu_indices(3)] = upper
    c = c + np.triu(c, 1).T
    ll = [-0.5 * (3 * math.log(2 * math.pi) + math.log(np.linalg.det(c)) + x @ np.linalg.inv(c) @ x) for x in e]
    assert abs(scores["constant"]["ll"] - np.mean(ll)) < 1e-9 * max(1.0, abs(np.mean(ll)))

    dice("predict", "--model", run, SEQUENCE, "-o", predicted)
    names, covs, _ = read_predict_csv(predicted.read_text(), 3)
    assert names == [f"image_0/{k:06d}.png" for k in range(1, 16)]
    assert all(np.all(np.linalg.eigvalsh(r) > 0) for r in covs)

    closed = json.loads(dice("trajectory", "--model", run, "--data", SEQUENCE, "--g2o", graphs, "--json"))
    assert all(m["converged"] for m in closed["methods"] if "converged" in m)
    graph = (graphs / "dice.g2o").read_text().splitlines()
    assert sum(line.startswith("VERTEX_SE2") for line in graph) == 16


def log_normal(x, s):
    return -0.5 * (len(x) * math.log(2 * math.pi) + math.log(np.linalg.det(s)) + x @ np.linalg.solve(s, x))


def test_the_carry_over_model_is_fitted_and_scored_as_the_formulas_say(tmp_path):
    run = tmp_path / "run"
    config = tiny_config(tmp_path, epochs=1)
    # validation_fraction 0: the whole of 0..10 is the training split the model is fitted on.
    cfg = json.loads(config.read_text())
    cfg["validation_fraction"] = 0.0
    config.write_text(json.dumps(cfg))
    dice("train", "--config", config, "--data", SEQUENCE, "--frames", "0..10", "--out", run)
    _, train = labels_of(dice("labels", "--data", SEQUENCE, "--frames", "0..10"))
    model = json.loads((run / "constant-ar1.json").read_text())
    a, q, p = (np.array(model[k]).reshape(3, 3) for k in ("a", "q", "stationary"))
    # Least squares of e_i on e_{i-1} (the 9 pairs of 10 consecutive errors), row-major.
    before, after = train[:-1], train[1:]
    want_a = (after.T @ before) @ np.linalg.inv(before.T @ before)
    radius = max(abs(np.linalg.eigvals(want_a)))
    if radius > 0.99:
        want_a *= 0.99 / radius
    np.testing.assert_allclose(a, want_a, rtol=1e-9, atol=1e-12)
    residuals = after - before @ want_a.T
    np.testing.assert_allclose(q, residuals.T @ residuals / len(residuals), rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(p, a @ p @ a.T + q, rtol=1e-9, atol=1e-15)

    report = json.loads(
        dice("eval", "--model", run, "--data", SEQUENCE, "--frames", "10..15", "--baseline", "constant,constant+ar1", "--json")
    )
    scores = {m["method"]: m for m in report["methods"]}
    _, held = labels_of(dice("labels", "--data", SEQUENCE, "--frames", "10..15"))
    # The held part is one run: its first error under P, each next one given the one before.
    conditional = [log_normal(held[0], p)] + [log_normal(held[i] - a @ held[i - 1], q) for i in range(1, len(held))]
    assert abs(scores["constant+ar1"]["sequence_ll"] - np.mean(conditional)) < 1e-9 * abs(np.mean(conditional))
    assert abs(scores["constant+ar1"]["ll"] - np.mean([log_normal(e, p) for e in held])) < 1e-9 * abs(scores["constant+ar1"]["ll"])
    # A per-frame method's sequence LL is its LL.
    assert abs(scores["constant"]["sequence_ll"] - scores["constant"]["ll"]) < 1e-12 * abs(scores["constant"]["ll"])


def read_planar_tum(path):
    rows = [l.split() for l in open(path) if l.strip() and not l.startswith("#")]
    return np.array([[float(r[1]), float(r[2]), 2 * math.atan2(float(r[6]), float(r[7]))] for r in rows])


def se2_relative(a, b):
    c, s = math.cos(a[2]), math.sin(a[2])
    d = b[:2] - a[:2]
    return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], b[2] - a[2]])


def test_eq_17_with_carried_over_errors_is_the_whitened_least_squares_solved_here(tmp_path):
    """`trajectory --baseline constant+ar1` minimises ‖r_1‖²_P + Σ ‖r_i − A r_{i−1}‖²_Q + the
    closure's term, r_i = h(x_{i−1}, x_i) ⊖ z_i: solved here by Gauss–Newton on a dense,
    finitely differenced Jacobian, from the motions of KITTI's estimate (planar_motion)."""
    run, out = tmp_path / "run", tmp_path / "out"
    config = tiny_config(tmp_path, epochs=1)
    cfg = json.loads(config.read_text())
    cfg["validation_fraction"] = 0.0
    config.write_text(json.dumps(cfg))
    dice("train", "--config", config, "--data", SEQUENCE, "--out", run)
    report = json.loads(
        dice("trajectory", "--model", run, "--data", SEQUENCE, "--baseline", "constant,constant+ar1", "--out", out, "--json")
    )
    assert all(m["converged"] for m in report["methods"] if m["method"] != "odometry")
    model = json.loads((run / "constant-ar1.json").read_text())
    a, q, p = (np.array(model[k]).reshape(3, 3) for k in ("a", "q", "stationary"))
    estimate = kitti_poses(SEQUENCE / "estimate.txt")
    z = [planar_motion(estimate[k - 1], estimate[k]) for k in range(1, 16)]
    closure = np.array(report["closure"])
    s = np.diag([report["closure_sigma"] ** 2, report["closure_sigma"] ** 2, report["closure_sigma_yaw"] ** 2])
    whiten = [np.linalg.inv(np.linalg.cholesky(m)) for m in (p, q, s)]
    wrap = lambda v: np.array([v[0], v[1], math.remainder(v[2], 2 * math.pi)])

    def residuals(flat):
        x = np.vstack([np.zeros(3), flat.reshape(-1, 3)])
        r = [wrap(se2_relative(x[i], x[i + 1]) - z[i]) for i in range(15)]
        w = [whiten[0] @ r[0]] + [whiten[1] @ (r[i] - a @ r[i - 1]) for i in range(1, 15)]
        return np.concatenate(w + [whiten[2] @ wrap(se2_relative(x[0], x[15]) - closure)])

    # From the dead-reckoned chain, in x_0's axes (x_0 is held fixed).
    x = [np.zeros(3)]
    for m in z:
        c, sn = math.cos(x[-1][2]), math.sin(x[-1][2])
        x.append(x[-1] + np.array([c * m[0] - sn * m[1], sn * m[0] + c * m[1], m[2]]))
    flat = np.concatenate(x[1:])
    for _ in range(30):
        v = residuals(flat)
        jac = np.column_stack([(residuals(flat + h) - residuals(flat - h)) / 2e-7 for h in 1e-7 * np.eye(len(flat))])
        flat = flat + np.linalg.lstsq(jac, -v, rcond=None)[0]
    want = flat.reshape(-1, 3)
    # planar_motion's motions (each in its first camera's level axes) differ from dice's
    # (every pose projected on one level plane) by up to 9e-8 m, which the whitening by
    # Q (σ_x 4e-5 m) and A (an entry of −20) carries to about 2e-6 m in the poses; the
    # independent errors' solution is 5 mm away.
    for method, tolerance in (("constant+ar1", 2e-5), ("constant", None)):
        poses = read_planar_tum(out / f"{method}.txt")
        got = np.array([se2_relative(poses[0], poses[k]) for k in range(1, 16)])
        gap = np.abs(got[:, :2] - want[:, :2]).max()
        if tolerance:
            assert gap < tolerance, f"{method}: {gap} m from the whitened solution"
        else:
            # Independent errors close the loop elsewhere: the carry-over is what was solved.
            assert gap > 1e-3, f"{method}: {gap} m"
