//! The loop-closure experiment of Sec. V-F judged: each method's covariances
//! closed onto the truth's s* by Eq. 17 ([`dice_graph::solve`]) and the result's
//! absolute errors against the truth (Table II).

use nalgebra::{DMatrix, SMatrix, SVector};

use crate::EvalError;
use crate::baseline::Labelled;
use crate::sequence::ConstantAr1;

pub use dice_graph::{GraphPose, LoopClosure, Pose2, Pose3, PoseGraph, PoseGraph3, Stop, chain, solve};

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
    /// Mean angle of the rotation between each pose and the truth's, radians (the
    /// yaw's |wrap(θ_i − θ*_i)| for planar poses).
    pub rotation_mean: f64,
    /// Poses compared (N).
    pub n: usize,
}

/// APE and rotation error of `estimate` against `truth` (x_0 … x_N each).
pub fn absolute_errors<P: GraphPose<D>, const D: usize>(
    estimate: &[P],
    truth: &[P],
) -> Result<TrajectoryErrors, EvalError> {
    if estimate.len() != truth.len() || estimate.len() < 2 {
        return Err(EvalError::Invalid(format!(
            "cannot compare a trajectory of {} poses with one of {}",
            estimate.len(),
            truth.len()
        )));
    }
    let d: Vec<f64> =
        estimate[1..].iter().zip(&truth[1..]).map(|(e, t)| (e.position() - t.position()).norm()).collect();
    let n = d.len() as f64;
    let mean = d.iter().sum::<f64>() / n;
    let var = if d.len() > 1 { d.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0) } else { 0.0 };
    Ok(TrajectoryErrors {
        ape_mean: mean,
        ape_standard_error: (var / n).sqrt(),
        ape_rmse: (d.iter().map(|v| v * v).sum::<f64>() / n).sqrt(),
        ape_max: d.iter().copied().fold(0.0, f64::max),
        rotation_mean: estimate[1..].iter().zip(&truth[1..]).map(|(e, t)| P::rotation_angle(t, e)).sum::<f64>() / n,
        n: d.len(),
    })
}

/// One method's loop-closed trajectory and its errors against the truth.
#[derive(Clone, Debug)]
pub struct ClosedLoop<P = Pose2, const D: usize = 3> {
    /// The method's label (`odometry` for the dead-reckoned chain).
    pub method: String,
    /// The problem solved (none for the dead-reckoned chain).
    pub graph: Option<PoseGraph<P, D>>,
    /// x_0 … x_N.
    pub poses: Vec<P>,
    /// Their errors against the truth.
    pub errors: TrajectoryErrors,
    /// Gauss–Newton steps (0 for the dead-reckoned odometry).
    pub iterations: usize,
    /// Why the solve stopped (none for the dead-reckoned odometry).
    pub stop: Option<Stop>,
}

/// One method's model of the odometry's errors along the chain, for Eq. 17: the
/// covariances R_i and, where the errors carry over from motion to motion
/// (e_i = A_i e_{i−1} + w_i, w_i ~ N(0, R_i), the first error's covariance R_1), the
/// A_i; without them the errors are independent ([`dice_graph`]'s module docs).
#[derive(Clone, Debug)]
pub struct ChainNoise {
    /// The method's label.
    pub method: String,
    /// R_1 … R_N.
    pub covariances: Vec<DMatrix<f64>>,
    /// A_1 … A_N (A_1 = 0), or empty: independent errors.
    pub carry_over: Vec<DMatrix<f64>>,
}

impl ChainNoise {
    /// Independent errors with a method's per-frame covariances (Eq. 17 as the paper).
    pub fn independent((method, covariances): Labelled) -> Self {
        Self { method, covariances, carry_over: Vec::new() }
    }

    /// The constant carry-over model over `n` consecutive motions: the first error
    /// under the stationary covariance P, each later w_i under Q with the one A.
    pub fn constant_ar1(method: String, model: &ConstantAr1, n: usize) -> Self {
        let (p, q, a) = (model.stationary(), model.q(), model.a());
        Self {
            method,
            covariances: (0..n).map(|i| if i == 0 { p.clone() } else { q.clone() }).collect(),
            carry_over: (0..n).map(|i| if i == 0 { DMatrix::zeros(a.nrows(), a.ncols()) } else { a.clone() }).collect(),
        }
    }
}

/// The experiment of Sec. V-F on one sequence: the odometry z_i = estimate_{i−1}⁻¹
/// estimate_i, closed onto s* = truth_0⁻¹ truth_N with the covariance S =
/// diag(σ_1², …, σ_D²) of `closure_sigma` (Eq. 17) once with each method's
/// model of the chain's errors, x_0 held at the truth. The first result is the
/// dead-reckoned odometry, then one per method.
pub fn close_loops<P: GraphPose<D>, const D: usize>(
    truth: &[P],
    estimate: &[P],
    closure_sigma: [f64; D],
    methods: &[ChainNoise],
) -> Result<(LoopClosure<P, D>, Vec<ClosedLoop<P, D>>), EvalError> {
    if truth.len() != estimate.len() || truth.len() < 2 {
        return Err(EvalError::Invalid(format!(
            "a loop closure needs two or more poses of the truth and the estimate each ({} and {})",
            truth.len(),
            estimate.len()
        )));
    }
    let motions: Vec<P> = estimate.windows(2).map(|w| P::between(&w[0], &w[1])).collect();
    let (start, last) = (truth[0], truth[truth.len() - 1]);
    if !closure_sigma.iter().all(|s| *s > 0.0) {
        return Err(EvalError::Invalid(format!(
            "the loop closure's deviations must be positive, not {closure_sigma:?}"
        )));
    }
    let covariance =
        SMatrix::<f64, D, D>::from_diagonal(&SVector::<f64, D>::from_iterator(closure_sigma.iter().map(|s| s * s)));
    let closure = LoopClosure { motion: P::between(&start, &last), covariance };
    let odometry = chain(&start, &motions);
    let mut out = vec![ClosedLoop {
        method: "odometry".into(),
        graph: None,
        errors: absolute_errors(&odometry, truth)?,
        poses: odometry,
        iterations: 0,
        stop: None,
    }];
    let fixed = |m: &DMatrix<f64>| SMatrix::<f64, D, D>::from_iterator(m.iter().copied());
    for ChainNoise { method, covariances, carry_over } in methods {
        if covariances.iter().chain(carry_over).any(|r| r.shape() != (D, D)) {
            return Err(EvalError::Invalid(format!("the {method} covariances are not {D}×{D} ({})", P::MOTION)));
        }
        let graph = PoseGraph {
            start,
            motions: motions.clone(),
            covariances: covariances.iter().map(fixed).collect(),
            closure: Some(closure.clone()),
            carry_over: carry_over.iter().map(fixed).collect(),
        };
        let solution = solve(&graph)
            .map_err(|e| EvalError::Invalid(format!("loop-closing with the {method} covariances: {e}")))?;
        out.push(ClosedLoop {
            method: method.clone(),
            errors: absolute_errors(&solution.poses, truth)?,
            poses: solution.poses,
            iterations: solution.iterations,
            stop: Some(solution.stop),
            graph: Some(graph),
        });
    }
    Ok((closure, out))
}

#[cfg(test)]
mod tests {
    use super::*;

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
