//! The loop-closure experiment of Sec. V-F: the chain of relative planar
//! motions z_i, each weighted by its covariance R_i, plus one loop closure s*
//! between the first and last poses with a small covariance S (Eq. 17):
//!
//! argmin_{x_1:N} Σ_i ‖h(x_{i−1}, x_i) − z_i‖²_{R_i} + ‖h(x_0, x_N) − s*‖²_S,
//!
//! where h(a, b) = (R(θ_a)ᵀ(p_b − p_a), θ_b − θ_a) is the motion from a to b in
//! a's axes, the quantity whose error e = z − z* the covariances describe. The
//! paper writes h as x_i − x_{i−1}; on SE(2) the difference has to be taken in
//! the earlier pose's frame, as the sensor measures it. x_0 is held at its true
//! value (it fixes the gauge), so the loop closure touches x_N alone and the
//! Gauss–Newton normal matrix is block-tridiagonal: each step is an exact
//! O(N) block-Cholesky solve, on any trajectory length.

use nalgebra::{Matrix3, Vector3};

use crate::EvalError;
use crate::baseline::Labelled;

use dice_core::se2::wrap_angle;
pub use dice_core::se2::{Pose2, dead_reckon, relative};

/// The loop closure s* from x_0 to x_N and its covariance S.
#[derive(Clone, Debug)]
pub struct LoopClosure {
    /// s*, the motion from the first pose to the last.
    pub motion: Pose2,
    /// S.
    pub covariance: Matrix3<f64>,
}

/// Eq. 17's problem: x_0, the measured motions z_i with their covariances R_i,
/// and an optional loop closure.
#[derive(Clone, Debug)]
pub struct PoseGraph {
    /// x_0, held fixed.
    pub start: Pose2,
    /// z_1 … z_N.
    pub motions: Vec<Pose2>,
    /// R_1 … R_N.
    pub covariances: Vec<Matrix3<f64>>,
    /// s* and S; without it the optimum is the dead-reckoned chain.
    pub closure: Option<LoopClosure>,
}

/// What [`solve`] found.
#[derive(Clone, Debug)]
pub struct Solution {
    /// x_0 … x_N.
    pub poses: Vec<Pose2>,
    /// The value of Eq. 17 at `poses`.
    pub cost: f64,
    /// Gauss–Newton steps taken.
    pub iterations: usize,
}

/// J_a and J_b of r = h(a, b) − z with respect to a and b (3×3 each).
fn jacobians(a: &Pose2, b: &Pose2) -> (Matrix3<f64>, Matrix3<f64>) {
    let (s, c) = a[2].sin_cos();
    let t = relative(a, b);
    // ∂(Rᵀ(p_b − p_a))/∂θ_a = (t_y, −t_x); ∂/∂p_a = −Rᵀ, ∂/∂p_b = Rᵀ.
    let ja = Matrix3::new(-c, -s, t[1], s, -c, -t[0], 0.0, 0.0, -1.0);
    let jb = Matrix3::new(c, s, 0.0, -s, c, 0.0, 0.0, 0.0, 1.0);
    (ja, jb)
}

/// r = h(a, b) − z, the angle wrapped.
fn residual(a: &Pose2, b: &Pose2, z: &Pose2) -> Vector3<f64> {
    let h = relative(a, b);
    Vector3::new(h[0] - z[0], h[1] - z[1], wrap_angle(h[2] - z[2]))
}

/// R⁻¹ by Cholesky, or an error naming the edge.
fn information(r: &Matrix3<f64>, what: &str) -> Result<Matrix3<f64>, EvalError> {
    r.cholesky()
        .map(|c| c.inverse())
        .filter(|w| w.iter().all(|v| v.is_finite()))
        .ok_or_else(|| EvalError::Invalid(format!("the covariance of {what} is not positive definite: {r:?}")))
}

/// The information matrices R_i⁻¹ of the motions and S⁻¹ of the closure, if any.
type Information = (Vec<Matrix3<f64>>, Option<Matrix3<f64>>);

impl PoseGraph {
    fn check(&self) -> Result<Information, EvalError> {
        if self.motions.len() != self.covariances.len() {
            return Err(EvalError::Invalid(format!(
                "{} motions but {} covariances",
                self.motions.len(),
                self.covariances.len()
            )));
        }
        let w = self
            .covariances
            .iter()
            .enumerate()
            .map(|(i, r)| information(r, &format!("motion {}", i + 1)))
            .collect::<Result<_, _>>()?;
        let ws = self.closure.as_ref().map(|l| information(&l.covariance, "the loop closure")).transpose()?;
        Ok((w, ws))
    }

    /// The value of Eq. 17 at `poses` (x_0 … x_N).
    pub fn cost(&self, poses: &[Pose2]) -> Result<f64, EvalError> {
        let (w, ws) = self.check()?;
        Ok(self.cost_with(poses, &w, ws.as_ref()))
    }

    fn cost_with(&self, poses: &[Pose2], w: &[Matrix3<f64>], ws: Option<&Matrix3<f64>>) -> f64 {
        let chain: f64 = self
            .motions
            .iter()
            .enumerate()
            .map(|(i, z)| {
                let r = residual(&poses[i], &poses[i + 1], z);
                (r.transpose() * w[i] * r)[0]
            })
            .sum();
        let closure = match (&self.closure, ws) {
            (Some(l), Some(ws)) => {
                let r = residual(&poses[0], poses.last().expect("non-empty"), &l.motion);
                (r.transpose() * ws * r)[0]
            }
            _ => 0.0,
        };
        chain + closure
    }
}

/// Solves Eq. 17 by Gauss–Newton from the dead-reckoned chain, with a halving
/// line search on the cost; stops when a step changes no pose by more than
/// 1e-12 (m or rad) or after 100 steps.
pub fn solve(graph: &PoseGraph) -> Result<Solution, EvalError> {
    let (w, ws) = graph.check()?;
    let n = graph.motions.len();
    let mut poses = dead_reckon(&graph.start, &graph.motions);
    let mut cost = graph.cost_with(&poses, &w, ws.as_ref());
    let mut iterations = 0;
    while iterations < 100 && n > 0 {
        iterations += 1;
        // Normal equations over x_1 … x_N: diagonal blocks a[k], upper blocks
        // c[k] = H_{k,k+1}, right-hand side −g (pose k + 1 is index k).
        let mut a = vec![Matrix3::zeros(); n];
        let mut c = vec![Matrix3::zeros(); n.saturating_sub(1)];
        let mut g = vec![Vector3::zeros(); n];
        for (i, z) in graph.motions.iter().enumerate() {
            let r = residual(&poses[i], &poses[i + 1], z);
            let (ja, jb) = jacobians(&poses[i], &poses[i + 1]);
            // Edge i + 1 joins pose i (index i − 1, fixed when i = 0) and pose i + 1 (index i).
            a[i] += jb.transpose() * w[i] * jb;
            g[i] += jb.transpose() * w[i] * r;
            if i > 0 {
                a[i - 1] += ja.transpose() * w[i] * ja;
                g[i - 1] += ja.transpose() * w[i] * r;
                c[i - 1] += ja.transpose() * w[i] * jb;
            }
        }
        if let (Some(l), Some(ws)) = (&graph.closure, &ws) {
            let r = residual(&poses[0], &poses[n], &l.motion);
            let (_, jb) = jacobians(&poses[0], &poses[n]);
            a[n - 1] += jb.transpose() * ws * jb;
            g[n - 1] += jb.transpose() * ws * r;
        }
        let step = solve_block_tridiagonal(&a, &c, &g.iter().map(|v| -v).collect::<Vec<_>>())
            .ok_or_else(|| EvalError::Invalid("the normal equations of Eq. 17 are singular".into()))?;
        let largest = step.iter().map(|d| d.amax()).fold(0.0, f64::max);
        // Halve the step until the cost does not rise (Gauss–Newton can overshoot far from the optimum).
        let mut t = 1.0;
        let accepted = loop {
            let trial: Vec<Pose2> = std::iter::once(poses[0])
                .chain(
                    poses[1..]
                        .iter()
                        .zip(&step)
                        .map(|(x, d)| [x[0] + t * d[0], x[1] + t * d[1], wrap_angle(x[2] + t * d[2])]),
                )
                .collect();
            let trial_cost = graph.cost_with(&trial, &w, ws.as_ref());
            if trial_cost <= cost {
                break Some((trial, trial_cost));
            }
            t *= 0.5;
            if t < 1e-6 {
                break None;
            }
        };
        let Some((trial, trial_cost)) = accepted else { break };
        poses = trial;
        cost = trial_cost;
        if t * largest < 1e-12 {
            break;
        }
    }
    Ok(Solution { poses, cost, iterations })
}

/// Solves H x = b for a symmetric positive-definite block-tridiagonal H with
/// diagonal blocks `a[k]` and upper blocks `c[k]` = H_{k,k+1}, by block
/// Cholesky (block Thomas): D_0 = a_0, D_k = a_k − c_{k−1}ᵀ D_{k−1}⁻¹ c_{k−1}.
fn solve_block_tridiagonal(a: &[Matrix3<f64>], c: &[Matrix3<f64>], b: &[Vector3<f64>]) -> Option<Vec<Vector3<f64>>> {
    let n = a.len();
    let mut d = Vec::with_capacity(n);
    let mut y = Vec::with_capacity(n);
    for k in 0..n {
        let (dk, yk) = if k == 0 {
            (a[0], b[0])
        } else {
            let prev: &nalgebra::Cholesky<f64, nalgebra::U3> = &d[k - 1];
            let l = prev.solve(&c[k - 1]); // D_{k−1}⁻¹ c_{k−1}
            (a[k] - c[k - 1].transpose() * l, b[k] - c[k - 1].transpose() * prev.solve(&y[k - 1]))
        };
        d.push(dk.cholesky()?);
        y.push(yk);
    }
    let mut x = vec![Vector3::zeros(); n];
    for k in (0..n).rev() {
        let rhs = if k + 1 < n { y[k] - c[k] * x[k + 1] } else { y[k] };
        x[k] = d[k].solve(&rhs);
    }
    Some(x)
}

/// Absolute errors of an estimated trajectory against the truth, pose by pose
/// (both start at the same x_0, so no alignment is applied).
#[derive(Clone, Debug, serde::Serialize)]
pub struct TrajectoryErrors {
    /// Mean ‖p_i − p*_i‖ over poses 1 … N, metres (Table II).
    pub ape_mean: f64,
    /// Its standard error, s/√N.
    pub ape_standard_error: f64,
    /// √(mean ‖p_i − p*_i‖²), metres (evo's APE RMSE).
    pub ape_rmse: f64,
    /// Largest ‖p_i − p*_i‖, metres.
    pub ape_max: f64,
    /// Mean |wrap(θ_i − θ*_i)|, radians.
    pub rotation_mean: f64,
    /// Poses compared (N).
    pub n: usize,
}

/// APE and rotation error of `estimate` against `truth` (x_0 … x_N each).
pub fn absolute_errors(estimate: &[Pose2], truth: &[Pose2]) -> Result<TrajectoryErrors, EvalError> {
    if estimate.len() != truth.len() || estimate.len() < 2 {
        return Err(EvalError::Invalid(format!(
            "cannot compare a trajectory of {} poses with one of {}",
            estimate.len(),
            truth.len()
        )));
    }
    let d: Vec<f64> = estimate[1..].iter().zip(&truth[1..]).map(|(e, t)| (e[0] - t[0]).hypot(e[1] - t[1])).collect();
    let n = d.len() as f64;
    let mean = d.iter().sum::<f64>() / n;
    let var = if d.len() > 1 { d.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0) } else { 0.0 };
    Ok(TrajectoryErrors {
        ape_mean: mean,
        ape_standard_error: (var / n).sqrt(),
        ape_rmse: (d.iter().map(|v| v * v).sum::<f64>() / n).sqrt(),
        ape_max: d.iter().copied().fold(0.0, f64::max),
        rotation_mean: estimate[1..].iter().zip(&truth[1..]).map(|(e, t)| wrap_angle(e[2] - t[2]).abs()).sum::<f64>()
            / n,
        n: d.len(),
    })
}

/// One method's loop-closed trajectory and its errors against the truth.
#[derive(Clone, Debug)]
pub struct ClosedLoop {
    /// The method's label (`odometry` for the dead-reckoned chain).
    pub method: String,
    /// The problem solved (none for the dead-reckoned chain).
    pub graph: Option<PoseGraph>,
    /// x_0 … x_N.
    pub poses: Vec<Pose2>,
    /// Their errors against the truth.
    pub errors: TrajectoryErrors,
    /// Gauss–Newton steps (0 for the dead-reckoned odometry).
    pub iterations: usize,
}

/// The covariance of g2o's and GTSAM's between-factor residual for a measurement z
/// whose error in dice's residual h − z has covariance `r`. g2o's EDGE_SE2 residual is
/// toVector(z⁻¹ · h) = (R(θ_z)ᵀ (t_h − t_z), θ_h − θ_z), exactly dice's residual with
/// its translation turned into z's axes, J (h − z) with J = diag(R(θ_z)ᵀ, 1); its
/// covariance is J R Jᵀ, and both objectives are then the same function of the
/// poses. (GTSAM's Log(z⁻¹ · h) equals toVector to first order in the residual.)
pub fn between_factor_covariance(z: &Pose2, r: &Matrix3<f64>) -> Matrix3<f64> {
    let (sin, cos) = z[2].sin_cos();
    let j = Matrix3::new(cos, sin, 0.0, -sin, cos, 0.0, 0.0, 0.0, 1.0);
    j * r * j.transpose()
}

impl PoseGraph {
    /// The problem in g2o's text format: `VERTEX_SE2` of the dead-reckoned chain
    /// (the initial values), one `EDGE_SE2` per motion and one for the loop closure
    /// from x_0 to x_N, each with its measurement and the upper triangle of the
    /// information (J R Jᵀ)⁻¹ of [`between_factor_covariance`], row by row, and
    /// `FIX 0` last (g2o reads it anywhere; GTSAM's `readG2o` reads no edge after it).
    pub fn to_g2o(&self) -> Result<String, EvalError> {
        let chain = dead_reckon(&self.start, &self.motions);
        let mut out = String::new();
        for (i, x) in chain.iter().enumerate() {
            out += &format!("VERTEX_SE2 {i} {} {} {}\n", x[0], x[1], x[2]);
        }
        let mut edge = |from: usize, to: usize, z: &Pose2, r: &Matrix3<f64>| -> Result<(), EvalError> {
            let info = between_factor_covariance(z, r).try_inverse().ok_or_else(|| {
                EvalError::Invalid(format!("the covariance of the motion from pose {from} to {to} is singular"))
            })?;
            let upper = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)].map(|(a, b)| info[(a, b)].to_string());
            out += &format!("EDGE_SE2 {from} {to} {} {} {} {}\n", z[0], z[1], z[2], upper.join(" "));
            Ok(())
        };
        for (i, (z, r)) in self.motions.iter().zip(&self.covariances).enumerate() {
            edge(i, i + 1, z, r)?;
        }
        if let Some(c) = &self.closure {
            edge(0, self.motions.len(), &c.motion, &c.covariance)?;
        }
        out += "FIX 0\n";
        Ok(out)
    }
}

/// The experiment of Sec. V-F on one sequence: the odometry z_i = estimate_{i−1} ⊖
/// estimate_i, closed onto s* = truth_0 ⊖ truth_N with the covariance
/// S = diag(σ_x², σ_y², σ_θ²) of `closure_sigma` (Eq. 17) once with each method's
/// covariances `(label, R_i)`, x_0 held at the truth. The first result is the
/// dead-reckoned odometry, then one per method.
pub fn close_loops(
    truth: &[Pose2],
    estimate: &[Pose2],
    closure_sigma: [f64; 3],
    methods: &[Labelled],
) -> Result<(LoopClosure, Vec<ClosedLoop>), EvalError> {
    if truth.len() != estimate.len() || truth.len() < 2 {
        return Err(EvalError::Invalid(format!(
            "a loop closure needs two or more poses of the truth and the estimate each ({} and {})",
            truth.len(),
            estimate.len()
        )));
    }
    let motions: Vec<Pose2> = estimate.windows(2).map(|w| relative(&w[0], &w[1])).collect();
    let (start, last) = (truth[0], truth[truth.len() - 1]);
    if !closure_sigma.iter().all(|s| *s > 0.0) {
        return Err(EvalError::Invalid(format!(
            "the loop closure's deviations must be positive, not {closure_sigma:?}"
        )));
    }
    let covariance = Matrix3::from_diagonal(&Vector3::from_iterator(closure_sigma.iter().map(|s| s * s)));
    let closure = LoopClosure { motion: relative(&start, &last), covariance };
    let odometry = dead_reckon(&start, &motions);
    let mut out = vec![ClosedLoop {
        method: "odometry".into(),
        graph: None,
        errors: absolute_errors(&odometry, truth)?,
        poses: odometry,
        iterations: 0,
    }];
    for (method, rs) in methods {
        if rs.iter().any(|r| r.shape() != (3, 3)) {
            return Err(EvalError::Invalid(format!("the {method} covariances are not 3×3 (planar motion)")));
        }
        let graph = PoseGraph {
            start,
            motions: motions.clone(),
            covariances: rs.iter().map(|r| Matrix3::from_iterator(r.iter().copied())).collect(),
            closure: Some(closure.clone()),
        };
        let solution = solve(&graph)
            .map_err(|e| EvalError::Invalid(format!("loop-closing with the {method} covariances: {e}")))?;
        out.push(ClosedLoop {
            method: method.clone(),
            errors: absolute_errors(&solution.poses, truth)?,
            poses: solution.poses,
            iterations: solution.iterations,
            graph: Some(graph),
        });
    }
    Ok((closure, out))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn diag(v: f64) -> Matrix3<f64> {
        Matrix3::from_diagonal_element(v)
    }

    /// The homogeneous matrix of a planar pose.
    fn se2(p: &Pose2) -> Matrix3<f64> {
        let (s, c) = p[2].sin_cos();
        Matrix3::new(c, -s, p[0], s, c, p[1], 0.0, 0.0, 1.0)
    }

    #[test]
    fn the_between_factor_objective_is_dices() {
        // g2o's residual toVector(z⁻¹ · a⁻¹ b), by homogeneous matrices, against dice's h(a, b) − z:
        // the same Mahalanobis distance under the turned covariance, for any poses.
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..50 {
            let mut pose = || [rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0), rng.random_range(-3.0..3.0)];
            let (a, b, z) = (pose(), pose(), pose());
            let m = se2(&z).try_inverse().unwrap() * se2(&a).try_inverse().unwrap() * se2(&b);
            let g2o = Vector3::new(m[(0, 2)], m[(1, 2)], m[(1, 0)].atan2(m[(0, 0)]));
            let h = relative(&a, &b);
            let dice = Vector3::new(h[0] - z[0], h[1] - z[1], wrap_angle(h[2] - z[2]));
            let l = Matrix3::new(0.3, 0.0, 0.0, 0.1, 0.2, 0.0, -0.05, 0.02, 0.1);
            let r = l * l.transpose();
            let turned = between_factor_covariance(&z, &r);
            let (d1, d2) =
                (dice.dot(&(r.try_inverse().unwrap() * dice)), g2o.dot(&(turned.try_inverse().unwrap() * g2o)));
            assert!((d1 - d2).abs() < 1e-9 * d1.max(1.0), "{d1} vs {d2}");
        }
    }

    #[test]
    fn jacobians_match_finite_differences() {
        let (a, b) = ([0.4, -0.2, 1.1], [1.0, 0.7, -2.8]);
        let (ja, jb) = jacobians(&a, &b);
        let h = 1e-6;
        for k in 0..3 {
            let mut ap = a;
            ap[k] += h;
            let mut am = a;
            am[k] -= h;
            let mut bp = b;
            bp[k] += h;
            let mut bm = b;
            bm[k] -= h;
            let z = [0.0; 3];
            let da = (residual(&ap, &b, &z) - residual(&am, &b, &z)) / (2.0 * h);
            let db = (residual(&a, &bp, &z) - residual(&a, &bm, &z)) / (2.0 * h);
            assert!((da - ja.column(k)).amax() < 1e-8, "∂/∂a_{k}: {da} vs {}", ja.column(k));
            assert!((db - jb.column(k)).amax() < 1e-8, "∂/∂b_{k}: {db} vs {}", jb.column(k));
        }
    }

    #[test]
    fn block_solve_matches_a_dense_solve() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let n = 7;
        // A random SPD block-tridiagonal matrix: JᵀJ of a random chain-structured J, plus I.
        let mut dense = DMatrix::<f64>::identity(3 * n, 3 * n);
        for k in 0..n {
            let j = DMatrix::<f64>::from_fn(3, 3 * n, |_, col| {
                if col / 3 == k || col / 3 == k + 1 { rng.random_range(-1.0..1.0) } else { 0.0 }
            });
            dense += j.transpose() * j;
        }
        let a: Vec<Matrix3<f64>> = (0..n).map(|k| dense.fixed_view::<3, 3>(3 * k, 3 * k).into_owned()).collect();
        let c: Vec<Matrix3<f64>> =
            (0..n - 1).map(|k| dense.fixed_view::<3, 3>(3 * k, 3 * k + 3).into_owned()).collect();
        let b: Vec<Vector3<f64>> = (0..n).map(|_| Vector3::new(rng.random(), rng.random(), rng.random())).collect();
        let x = solve_block_tridiagonal(&a, &c, &b).unwrap();
        let rhs = DMatrix::from_iterator(3 * n, 1, b.iter().flat_map(|v| v.iter().copied()));
        let want = dense.lu().solve(&rhs).unwrap();
        for k in 0..n {
            for i in 0..3 {
                assert!((x[k][i] - want[3 * k + i]).abs() < 1e-10);
            }
        }
    }

    /// A random curved loop, its noisy motions and random covariances.
    fn noisy_loop(n: usize, seed: u64) -> (PoseGraph, Vec<Pose2>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let truth: Vec<Pose2> = (0..=n)
            .map(|i| {
                let a = std::f64::consts::TAU * i as f64 / n as f64;
                [a.cos(), 0.7 * a.sin(), wrap_angle(a + 1.5)]
            })
            .collect();
        let mut covariances = Vec::new();
        let motions = truth
            .windows(2)
            .map(|w| {
                let s = rng.random_range(0.005..0.05);
                covariances.push(Matrix3::new(s * s, 0.3 * s * s, 0.0, 0.3 * s * s, s * s, 0.0, 0.0, 0.0, 0.1 * s * s));
                let t = relative(&w[0], &w[1]);
                [
                    t[0] + rng.random_range(-s..s),
                    t[1] + rng.random_range(-s..s),
                    t[2] + rng.random_range(-0.3 * s..0.3 * s),
                ]
            })
            .collect();
        let closure = Some(LoopClosure { motion: relative(&truth[0], &truth[n]), covariance: diag(1e-8) });
        (PoseGraph { start: truth[0], motions, covariances, closure }, truth)
    }

    #[test]
    fn the_solution_is_a_stationary_point_of_eq_17() {
        let (graph, truth) = noisy_loop(40, 1);
        let sol = solve(&graph).unwrap();
        // Central differences of the cost in every coordinate of x_1 … x_N vanish
        // (relative to the scale of the cost's curvature there).
        let h = 1e-7;
        for i in 1..sol.poses.len() {
            for k in 0..3 {
                let mut p = sol.poses.clone();
                p[i][k] += h;
                let up = graph.cost(&p).unwrap();
                p[i][k] -= 2.0 * h;
                let down = graph.cost(&p).unwrap();
                let grad = (up - down) / (2.0 * h);
                let curvature = (up + down - 2.0 * sol.cost) / (h * h);
                assert!(
                    grad.abs() < 1e-4 * curvature.abs().max(1.0),
                    "pose {i} coordinate {k}: gradient {grad}, curvature {curvature}"
                );
            }
        }
        // The tight loop closure pulls the last pose onto the truth, far from where dead reckoning ends.
        let last = sol.poses.last().unwrap();
        let open = *dead_reckon(&graph.start, &graph.motions).last().unwrap();
        assert!((last[0] - truth[40][0]).hypot(last[1] - truth[40][1]) < 1e-3);
        assert!((open[0] - truth[40][0]).hypot(open[1] - truth[40][1]) > 1e-2);
    }

    #[test]
    fn without_a_loop_closure_the_solution_is_the_dead_reckoned_chain() {
        let (mut graph, _) = noisy_loop(30, 2);
        graph.closure = None;
        let sol = solve(&graph).unwrap();
        let chain = dead_reckon(&graph.start, &graph.motions);
        assert!(sol.cost < 1e-20);
        for (a, b) in sol.poses.iter().zip(&chain) {
            assert!((0..3).all(|k| (a[k] - b[k]).abs() < 1e-12), "{a:?} vs {b:?}");
        }
    }

    /// N equal steps along x, each measured 1 cm short, closed onto the true end.
    fn straight_chain(n: usize, variances: &[f64], loop_variance: f64) -> PoseGraph {
        PoseGraph {
            start: [0.0; 3],
            motions: vec![[0.09, 0.0, 0.0]; n],
            covariances: variances.iter().map(|&v| diag(v)).collect(),
            closure: Some(LoopClosure { motion: [0.1 * n as f64, 0.0, 0.0], covariance: diag(loop_variance) }),
        }
    }

    #[test]
    fn with_equal_covariances_the_correction_spreads_evenly() {
        let (n, r, s) = (10, 1e-4, 1e-6);
        let sol = solve(&straight_chain(n, &vec![r; n], s)).unwrap();
        // Closed form of the linear problem: each step gains c minimising
        // N c²/r + (N c − m)²/s for the misclosure m = N · 0.01, so c = m / (N + s/r).
        let c = 0.01 * n as f64 / (n as f64 + s / r);
        for (i, w) in sol.poses.windows(2).enumerate() {
            let step = relative(&w[0], &w[1]);
            assert!((step[0] - (0.09 + c)).abs() < 1e-12, "step {i}: {step:?}, want {}", 0.09 + c);
            assert!(step[1].abs() < 1e-12 && step[2].abs() < 1e-12);
        }
    }

    #[test]
    fn with_one_very_uncertain_edge_the_correction_goes_into_it() {
        let n = 10;
        let mut variances = vec![1e-6; n];
        variances[4] = 1.0;
        let sol = solve(&straight_chain(n, &variances, 1e-8)).unwrap();
        let steps: Vec<f64> = sol.poses.windows(2).map(|w| relative(&w[0], &w[1])[0]).collect();
        let misclosure = 0.01 * n as f64;
        assert!((steps[4] - 0.09 - misclosure).abs() < 1e-4 * misclosure, "{steps:?}");
        for (i, s) in steps.iter().enumerate().filter(|(i, _)| *i != 4) {
            assert!((s - 0.09).abs() < 1e-5 * misclosure, "step {i} moved: {s}");
        }
    }

    #[test]
    fn absolute_errors_by_hand() {
        let truth = [[0.0; 3], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]];
        let est = [[0.0; 3], [1.0, 0.3, 0.1], [2.4, 0.0, -0.2]];
        let e = absolute_errors(&est, &truth).unwrap();
        assert!((e.ape_mean - 0.35).abs() < 1e-12);
        assert!((e.ape_standard_error - (0.005_f64 / 2.0).sqrt()).abs() < 1e-12);
        assert!((e.ape_rmse - (0.125_f64).sqrt()).abs() < 1e-12);
        assert!((e.rotation_mean - 0.15).abs() < 1e-12 && (e.ape_max - 0.4).abs() < 1e-12);
    }
}
