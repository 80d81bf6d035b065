"""`dice trajectory --g2o` read and solved by GTSAM (its own g2o reader and optimiser):
the optimum is dice's loop-closed trajectory, for dice's and the constant's covariances."""

import numpy as np
import gtsam

from conftest import dice as dice_cli, tiny_config


def read_tum_xy(path):
    rows = [l.split() for l in path.read_text().splitlines() if l and not l.startswith("#")]
    return np.array([[float(r[1]), float(r[2])] for r in rows])


def test_gtsam_solves_the_written_graphs_to_dices_trajectories(tmp_path):
    data = tmp_path / "vo"
    dice_cli("simulate", "vo", "--out", data, "--scenario", "dynamic", "--n", "300", "--seed", "11")
    run = tmp_path / "run"
    dice_cli("train", "--config", tiny_config(tmp_path), "--data", data, "--out", run)
    graphs, poses = tmp_path / "g2o", tmp_path / "poses"
    dice_cli(
        "trajectory", "--model", run, "--data", data / "tum", "--baseline", "constant",
        "--g2o", graphs, "--out", poses,
    )
    for name in ["dice", "constant"]:
        graph, initial = gtsam.readG2o(str(graphs / f"{name}.g2o"), False)
        assert initial.size() == 301 and graph.size() == 301, (initial.size(), graph.size())
        # FIX 0: x₀ held where the file puts it.
        graph.add(gtsam.PriorFactorPose2(0, initial.atPose2(0), gtsam.noiseModel.Constrained.All(3)))
        params = gtsam.GaussNewtonParams()
        params.setRelativeErrorTol(1e-14)
        params.setAbsoluteErrorTol(1e-14)
        params.setMaxIterations(50)
        solved = gtsam.GaussNewtonOptimizer(graph, initial, params).optimize()
        xy = np.array([[solved.atPose2(k).x(), solved.atPose2(k).y()] for k in range(301)])
        want = read_tum_xy(poses / f"{name}.txt")
        assert want.shape == (301, 2)
        gap = np.hypot(*(xy - want).T).max()
        assert gap < 1e-4, f"{name}: GTSAM's optimum is {gap} m from dice's trajectory"
        # The loop closure moved the trajectory: a graph without it would not have passed.
        start = np.array([[initial.atPose2(k).x(), initial.atPose2(k).y()] for k in range(301)])
        assert np.hypot(*(start - want).T).max() > 1e-3
