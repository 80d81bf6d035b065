"""`dice trajectory --g2o` read and solved by GTSAM (its own g2o reader and optimiser):
the optimum is dice's loop-closed trajectory, for dice's and the constant's covariances."""

import numpy as np
import gtsam

from conftest import dice as dice_cli, tiny_config


def read_tum_xy(path):
    rows = [l.split() for l in path.read_text().splitlines() if l and not l.startswith("#")]
    return np.array([[float(r[1]), float(r[2])] for r in rows])


def gauss_newton(graph, initial):
    """GTSAM's Gauss-Newton to convergence (tolerances far below the test's 1e-4 m)."""
    params = gtsam.GaussNewtonParams()
    params.setRelativeErrorTol(1e-14)
    params.setAbsoluteErrorTol(1e-14)
    params.setMaxIterations(50)
    return gtsam.GaussNewtonOptimizer(graph, initial, params).optimize()


def closed_simulated_loop(tmp_path, n, baseline):
    """A simulated dynamic loop of n frames, a tiny run trained on it, and its loop closed
    with `baseline` beside dice: the folders of `--g2o` and `--out`."""
    data = tmp_path / "vo"
    dice_cli("simulate", "vo", "--out", data, "--scenario", "dynamic", "--n", str(n), "--seed", "11")
    run = tmp_path / "run"
    dice_cli("train", "--config", tiny_config(tmp_path), "--data", data, "--out", run)
    graphs, poses = tmp_path / "g2o", tmp_path / "poses"
    dice_cli("trajectory", "--model", run, "--data", data / "tum", "--baseline", baseline, "--g2o", graphs, "--out", poses)
    return graphs, poses


def test_gtsam_solves_the_written_graphs_to_dices_trajectories(tmp_path):
    graphs, poses = closed_simulated_loop(tmp_path, 300, "constant")
    for name in ["dice", "constant"]:
        graph, initial = gtsam.readG2o(str(graphs / f"{name}.g2o"), False)
        assert initial.size() == 301 and graph.size() == 301, (initial.size(), graph.size())
        # FIX 0: x₀ held where the file puts it.
        graph.add(gtsam.PriorFactorPose2(0, initial.atPose2(0), gtsam.noiseModel.Constrained.All(3)))
        solved = gauss_newton(graph, initial)
        xy = np.array([[solved.atPose2(k).x(), solved.atPose2(k).y()] for k in range(301)])
        want = read_tum_xy(poses / f"{name}.txt")
        assert want.shape == (301, 2)
        gap = np.hypot(*(xy - want).T).max()
        assert gap < 1e-4, f"{name}: GTSAM's optimum is {gap} m from dice's trajectory"
        # The loop closure moved the trajectory: a graph without it would not have passed.
        start = np.array([[initial.atPose2(k).x(), initial.atPose2(k).y()] for k in range(301)])
        assert np.hypot(*(start - want).T).max() > 1e-3


def write_tum(path, stamps, poses):
    lines = ["# timestamp tx ty tz qx qy qz qw"]
    for t, p in zip(stamps, poses):
        q = p.rotation().toQuaternion()
        x = p.translation()
        lines.append(f"{t:.6f} {x[0]:.12f} {x[1]:.12f} {x[2]:.12f} {q.x():.15f} {q.y():.15f} {q.z():.15f} {q.w():.15f}")
    path.write_text("\n".join(lines) + "\n")


def test_gtsam_solves_the_written_se3_graphs_to_dices_trajectories(tmp_path):
    # A 6-DoF sequence: the simulator's frames and stamps, with a helix through space as the
    # truth and an estimate that chains the true motions perturbed by noise (larger on
    # frames 120-160), both made here with GTSAM's Pose3, not dice's.
    data = tmp_path / "vo"
    dice_cli("simulate", "vo", "--out", data, "--scenario", "dynamic", "--n", "300", "--seed", "11")
    tum = data / "tum"
    stamps = [float(l.split()[0]) for l in (tum / "rgb.txt").read_text().splitlines() if l and not l.startswith("#")]
    assert len(stamps) == 301

    def truth(i):
        a = 2 * np.pi * i / 300
        rotation = gtsam.Rot3.Ypr(a + np.pi / 2, 0.1 * np.sin(a), 0.05 * np.cos(3 * a))
        return gtsam.Pose3(rotation, np.array([2 * np.cos(a), 1.5 * np.sin(a), 0.3 * np.sin(2 * a)]))

    rng = np.random.default_rng(5)
    gt = [truth(i) for i in range(301)]
    est = [gt[0]]
    for i in range(1, 301):
        s = 0.01 if 120 <= i < 160 else 0.002
        noise = gtsam.Pose3.Expmap(rng.normal(0.0, s, 6))
        est.append(est[-1].compose(gt[i - 1].between(gt[i]).compose(noise)))
    write_tum(tum / "groundtruth.txt", stamps, gt)
    write_tum(tum / "estimate.txt", stamps, est)
    (tum / "cramer-rao.csv").unlink()  # the simulator's planar bound, not this motion's

    run = tmp_path / "run"
    dice_cli("train", "--config", tiny_config(tmp_path), "--data", tum, "--full-motion", "--out", run)
    graphs, poses = tmp_path / "g2o", tmp_path / "poses"
    dice_cli(
        "trajectory", "--model", run, "--data", tum, "--full-motion", "--baseline", "constant",
        "--g2o", graphs, "--out", poses,
    )
    for name in ["dice", "constant"]:
        read, initial = gtsam.readG2o(str(graphs / f"{name}.g2o"), True)
        assert initial.size() == 301 and read.size() == 301, (initial.size(), read.size())
        # g2o's EDGE_SE3:QUAT information is for the residual (t, q.xyz), q.xyz ≈ φ/2; GTSAM's
        # reader only reorders it to its (φ, t) and takes it for φ, so the rotation rows and
        # columns are halved here (the docs state this).
        half = np.diag([0.5, 0.5, 0.5, 1.0, 1.0, 1.0])
        graph = gtsam.NonlinearFactorGraph()
        for k in range(read.size()):
            f = read.at(k)
            r = f.noiseModel().R()
            info = half @ (r.T @ r) @ half
            graph.add(gtsam.BetweenFactorPose3(f.keys()[0], f.keys()[1], f.measured(),
                                               gtsam.noiseModel.Gaussian.Information(info)))
        graph.add(gtsam.PriorFactorPose3(0, initial.atPose3(0), gtsam.noiseModel.Constrained.All(6)))
        solved = gauss_newton(graph, initial)
        xyz = np.array([solved.atPose3(k).translation() for k in range(301)])
        rows = [l.split() for l in (poses / f"{name}.txt").read_text().splitlines() if l and not l.startswith("#")]
        want = np.array([[float(v) for v in r[1:4]] for r in rows])
        assert want.shape == (301, 3)
        gap = np.linalg.norm(xyz - want, axis=1).max()
        assert gap < 1e-4, f"{name}: GTSAM's optimum is {gap} m from dice's trajectory"
        start = np.array([initial.atPose3(k).translation() for k in range(301)])
        assert np.linalg.norm(start - want, axis=1).max() > 1e-3


def dice_residual(a, b, z):
    """dice's SE(2) residual r = h(a, b) ⊖ z: (t_h − t_z, θ_h − θ_z), h = a⁻¹ b."""
    h = a.between(b)
    return np.array([h.x() - z.x(), h.y() - z.y(), np.remainder(h.theta() - z.theta() + np.pi, 2 * np.pi) - np.pi])


def whitened_factor(keys, noise, error):
    """A GTSAM CustomFactor of `error(poses)` over `keys`, its Jacobians by central differences
    in GTSAM's own retraction."""

    def evaluate(this, values, jacobians):
        poses = [values.atPose2(k) for k in this.keys()]
        if jacobians is not None:
            for j in range(len(poses)):
                columns = []
                for c in range(3):
                    step = np.eye(3)[c] * 1e-7
                    up, down = list(poses), list(poses)
                    up[j], down[j] = poses[j].retract(step), poses[j].retract(-step)
                    columns.append((error(up) - error(down)) / 2e-7)
                jacobians[j] = np.column_stack(columns)
        return error(poses)

    return gtsam.CustomFactor(noise, keys, evaluate)


def solve_carry_over_graph(path):
    """GTSAM's solution of a graph `--g2o` wrote in dice's carry-over line format: a custom
    factor per motion on the whitened residual r_i − A_i r_{i−1} (three poses), x_0 fixed;
    (the solved x, y of every pose, the file's starting x, y)."""
    lines = [l.split() for l in path.read_text().splitlines()]
    vertices = [gtsam.Pose2(*map(float, l[2:5])) for l in lines if l[0] == "VERTEX"]
    motions = [l for l in lines if l[0] == "MOTION"]
    (closure,) = [l for l in lines if l[0] == "CLOSURE"]
    n = len(motions)
    assert len(vertices) == n + 1 and lines[-1] == ["FIX", "0"]
    z = [gtsam.Pose2(*map(float, m[2:5])) for m in motions]
    r = [np.array(list(map(float, m[5:14]))).reshape(3, 3) for m in motions]
    a = [np.array(list(map(float, m[14:23]))).reshape(3, 3) for m in motions]
    assert np.allclose(a[0], 0) and not np.allclose(a[1], 0)
    graph = gtsam.NonlinearFactorGraph()
    graph.add(gtsam.PriorFactorPose2(0, vertices[0], gtsam.noiseModel.Constrained.All(3)))
    for i in range(n):
        noise = gtsam.noiseModel.Gaussian.Covariance(r[i])
        if i == 0:
            error = lambda p, z=z[0]: dice_residual(p[0], p[1], z)
            graph.add(whitened_factor([0, 1], noise, error))
        else:
            error = lambda p, i=i: dice_residual(p[1], p[2], z[i]) - a[i] @ dice_residual(p[0], p[1], z[i - 1])
            graph.add(whitened_factor([i - 1, i, i + 1], noise, error))
    s_star = gtsam.Pose2(*map(float, closure[3:6]))
    s = np.array(list(map(float, closure[6:15]))).reshape(3, 3)
    graph.add(whitened_factor([0, n], gtsam.noiseModel.Gaussian.Covariance(s), lambda p: dice_residual(p[0], p[1], s_star)))
    initial = gtsam.Values()
    for k, v in enumerate(vertices):
        initial.insert(k, v)
    solved = gauss_newton(graph, initial)
    xy = np.array([[solved.atPose2(k).x(), solved.atPose2(k).y()] for k in range(n + 1)])
    return xy, np.array([[v.x(), v.y()] for v in vertices])


def test_gtsam_solves_the_written_carry_over_graph_to_dices_trajectory(tmp_path):
    """`--g2o` writes constant+ar1's graph, whose whitened residuals r_i − A r_{i−1} couple three
    poses, in dice's line format; GTSAM solves it with a custom factor per motion to dice's
    loop-closed trajectory."""
    graphs, poses = closed_simulated_loop(tmp_path, 120, "constant+ar1")
    xy, start = solve_carry_over_graph(graphs / "constant+ar1.carry-over.txt")
    want = read_tum_xy(poses / "constant+ar1.txt")
    gap = np.hypot(*(xy - want).T).max()
    assert gap < 1e-4, f"GTSAM's optimum is {gap} m from dice's trajectory"
    assert np.hypot(*(start - want).T).max() > 1e-3
