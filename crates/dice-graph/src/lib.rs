//! `dice-graph` owns the pose graph of the loop-closure experiment (Sec. V-F):
//! the chain of relative motions z_i, each weighted by its covariance R_i, plus
//! one loop closure s* between the first and last poses with a small covariance
//! S (Eq. 17):
//!
//! argmin_{x_1:N} Σ_i ‖h(x_{i−1}, x_i) ⊖ z_i‖²_{R_i} + ‖h(x_0, x_N) ⊖ s*‖²_S,
//!
//! where h(a, b) = a⁻¹ b is the motion from a to b in a's axes, the quantity
//! whose error the covariances describe, and ⊖ is the difference the labels are
//! taken with ([`GraphPose::residual`]). The paper writes h as x_i − x_{i−1}; on a
//! Lie group the difference has to be taken in the earlier pose's frame, as the
//! sensor measures it. It is solved on two groups:
//!
//! - SE(2), planar poses (x, y, θ) and the planar errors (p = 3):
//!   r = (t_h − t_z, θ_h − θ_z);
//! - SE(3), [`Pose3`], and the 6-DoF errors of `--full-motion` (p = 6):
//!   r = (t_h − t_z, log(R_zᵀ R_h)), the translation difference and the rotation
//!   vector, minus the label e = (t_z − t_*, log(R_*ᵀ R_z)) when h is the truth.
//!
//! x_0 is held at its true value (it fixes the gauge), so the loop closure
//! touches x_N alone and the Gauss–Newton normal matrix is block-tridiagonal:
//! each step is an exact O(N) block-Cholesky solve, on any trajectory length.
//!
//! Errors that come in runs (issue 47): where the graph has carry-over terms A_i
//! ([`PoseGraph::carry_over`]), the errors follow e_i = A_i e_{i−1} + w_i, and each
//! motion's term is the whitened residual w_i = r_i − A_i r_{i−1} in the norm of
//! R_i, the covariance of w_i (of e_1 for the first motion):
//!
//! argmin_{x_1:N} ‖r_1‖²_{R_1} + Σ_{i≥2} ‖r_i − A_i r_{i−1}‖²_{R_i} + ‖h(x_0, x_N) ⊖ s*‖²_S,
//!
//! the negative log-density of the stacked residuals under the block-banded
//! covariance M D Mᵀ the model implies (M = (I − 𝒜)⁻¹, 𝒜 the A_i below the
//! diagonal, D = diag(R_i)). Each w_i couples three poses, so the normal matrix
//! is block-pentadiagonal, solved by the same banded block Cholesky; with every
//! A_i = 0 it is Eq. 17 itself.
//!
//! It is its own crate because a user feeds dice's covariances to it as to any
//! factor graph: it depends on no model, data set or metric, and [`solve`] says
//! whether it converged ([`Stop`]). The g2o files it writes ([`PoseGraph::to_g2o`])
//! are the same problem for another solver.

use nalgebra::{Isometry3, Matrix3, SMatrix, SVector, Translation3, UnitQuaternion, Vector3};

use dice_core::se2::wrap_angle;
pub use dice_core::se2::{Pose2, relative};

/// A pose graph that cannot be solved or written: unequal lengths, a covariance
/// that is not positive definite, singular normal equations.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct GraphError(pub String);

/// A pose in space (world from body): the poses and motions of 6-DoF loops.
pub type Pose3 = Isometry3<f64>;

/// A pose group Eq. 17 is solved on, with D degrees of freedom: the motion
/// between poses, dice's residual of a measured motion and its Jacobians, the
/// retraction Gauss–Newton steps with, and the g2o types it is written as.
pub trait GraphPose<const D: usize>: Copy + std::fmt::Debug {
    /// What the covariances describe, for messages.
    const MOTION: &'static str;
    /// g2o's vertex and edge tags.
    const G2O_VERTEX: &'static str;
    /// See [`GraphPose::G2O_VERTEX`].
    const G2O_EDGE: &'static str;
    /// h(a, b) = a⁻¹ b, the motion from a to b in a's axes.
    fn between(a: &Self, b: &Self) -> Self;
    /// a · z, the pose reached by the motion z from a.
    fn compose(a: &Self, z: &Self) -> Self;
    /// r = h(a, b) ⊖ z in dice's convention (see the module docs).
    fn residual(a: &Self, b: &Self, z: &Self) -> SVector<f64, D>;
    /// ∂r/∂δ_a and ∂r/∂δ_b for the increments of [`GraphPose::retract`].
    fn jacobians(a: &Self, b: &Self, z: &Self) -> (SMatrix<f64, D, D>, SMatrix<f64, D, D>);
    /// x ⊞ δ.
    fn retract(&self, step: &SVector<f64, D>) -> Self;
    /// The position, metres ((x, y, 0) for a planar pose).
    fn position(&self) -> Vector3<f64>;
    /// The angle of the rotation from a to b, radians.
    fn rotation_angle(a: &Self, b: &Self) -> f64;
    /// The covariance of g2o's between-factor residual for a measurement z whose
    /// error in dice's residual has covariance `r`.
    fn between_factor_covariance(z: &Self, r: &SMatrix<f64, D, D>) -> SMatrix<f64, D, D>;
    /// The pose's values as g2o and TUM write them: (x, y, θ) on SE(2), (x, y, z,
    /// qx, qy, qz, qw) on SE(3).
    fn fields(x: &Self) -> Vec<f64>;
}

impl GraphPose<3> for Pose2 {
    const MOTION: &'static str = "planar motion";
    const G2O_VERTEX: &'static str = "VERTEX_SE2";
    const G2O_EDGE: &'static str = "EDGE_SE2";

    fn between(a: &Self, b: &Self) -> Self {
        relative(a, b)
    }

    fn compose(a: &Self, z: &Self) -> Self {
        dice_core::se2::compose(a, z)
    }

    fn residual(a: &Self, b: &Self, z: &Self) -> Vector3<f64> {
        let h = relative(a, b);
        Vector3::new(h[0] - z[0], h[1] - z[1], wrap_angle(h[2] - z[2]))
    }

    fn jacobians(a: &Self, b: &Self, _z: &Self) -> (Matrix3<f64>, Matrix3<f64>) {
        let (s, c) = a[2].sin_cos();
        let t = relative(a, b);
        // ∂(Rᵀ(p_b − p_a))/∂θ_a = (t_y, −t_x); ∂/∂p_a = −Rᵀ, ∂/∂p_b = Rᵀ.
        let ja = Matrix3::new(-c, -s, t[1], s, -c, -t[0], 0.0, 0.0, -1.0);
        let jb = Matrix3::new(c, s, 0.0, -s, c, 0.0, 0.0, 0.0, 1.0);
        (ja, jb)
    }

    /// (x, y, θ) + δ, the angle wrapped.
    fn retract(&self, d: &Vector3<f64>) -> Self {
        [self[0] + d[0], self[1] + d[1], wrap_angle(self[2] + d[2])]
    }

    fn position(&self) -> Vector3<f64> {
        Vector3::new(self[0], self[1], 0.0)
    }

    fn rotation_angle(a: &Self, b: &Self) -> f64 {
        wrap_angle(b[2] - a[2]).abs()
    }

    /// g2o's EDGE_SE2 residual is toVector(z⁻¹ · h) = (R(θ_z)ᵀ (t_h − t_z), θ_h − θ_z),
    /// exactly dice's residual with its translation turned into z's axes, J r with
    /// J = diag(R(θ_z)ᵀ, 1); its covariance is J R Jᵀ, and both objectives are then
    /// the same function of the poses. (GTSAM's Log(z⁻¹ · h) equals toVector to first
    /// order in the residual.)
    fn between_factor_covariance(z: &Self, r: &Matrix3<f64>) -> Matrix3<f64> {
        let (sin, cos) = z[2].sin_cos();
        let j = Matrix3::new(cos, sin, 0.0, -sin, cos, 0.0, 0.0, 0.0, 1.0);
        j * r * j.transpose()
    }

    fn fields(x: &Self) -> Vec<f64> {
        x.to_vec()
    }
}

/// J_r⁻¹(φ), the inverse right Jacobian of SO(3): log(Exp(φ) Exp(ε)) = φ + J_r⁻¹(φ) ε
/// to first order, J_r⁻¹ = I + ½[φ]× + (1/θ² − (1 + cos θ)/(2θ sin θ)) [φ]×², θ = ‖φ‖.
fn right_jacobian_inverse(phi: &Vector3<f64>) -> Matrix3<f64> {
    let theta = phi.norm();
    let w = phi.cross_matrix();
    let k = if theta < 1e-5 {
        1.0 / 12.0 + theta * theta / 720.0
    } else {
        1.0 / (theta * theta) - (1.0 + theta.cos()) / (2.0 * theta * theta.sin())
    };
    Matrix3::identity() + 0.5 * w + k * w * w
}

/// [[a, b], [c, d]] of 3×3 blocks.
fn blocks(a: Matrix3<f64>, b: Matrix3<f64>, c: Matrix3<f64>, d: Matrix3<f64>) -> SMatrix<f64, 6, 6> {
    let mut m = SMatrix::<f64, 6, 6>::zeros();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&a);
    m.fixed_view_mut::<3, 3>(0, 3).copy_from(&b);
    m.fixed_view_mut::<3, 3>(3, 0).copy_from(&c);
    m.fixed_view_mut::<3, 3>(3, 3).copy_from(&d);
    m
}

fn split(v: &SVector<f64, 6>) -> (Vector3<f64>, Vector3<f64>) {
    (v.fixed_rows::<3>(0).into_owned(), v.fixed_rows::<3>(3).into_owned())
}

impl GraphPose<6> for Pose3 {
    const MOTION: &'static str = "6-DoF motion";
    const G2O_VERTEX: &'static str = "VERTEX_SE3:QUAT";
    const G2O_EDGE: &'static str = "EDGE_SE3:QUAT";

    fn between(a: &Self, b: &Self) -> Self {
        a.inverse() * b
    }

    fn compose(a: &Self, z: &Self) -> Self {
        a * z
    }

    fn residual(a: &Self, b: &Self, z: &Self) -> SVector<f64, 6> {
        let h = a.inverse() * b;
        let t = h.translation.vector - z.translation.vector;
        let r = (z.rotation.inverse() * h.rotation).scaled_axis();
        SVector::<f64, 6>::new(t.x, t.y, t.z, r.x, r.y, r.z)
    }

    /// With the increments of [`GraphPose::retract`] (t ← t + R δt, R ← R Exp(δφ)):
    /// t_h = R_aᵀ(t_b − t_a) moves by −δt_a + [t_h]× δφ_a + R_h δt_b, and
    /// log(R_zᵀ R_h) by J_r⁻¹(r_R) (δφ_b − R_hᵀ δφ_a).
    fn jacobians(a: &Self, b: &Self, z: &Self) -> (SMatrix<f64, 6, 6>, SMatrix<f64, 6, 6>) {
        let h = a.inverse() * b;
        let rh = h.rotation.to_rotation_matrix().into_inner();
        let jinv = right_jacobian_inverse(&(z.rotation.inverse() * h.rotation).scaled_axis());
        let zero = Matrix3::zeros();
        let ja = blocks(-Matrix3::identity(), h.translation.vector.cross_matrix(), zero, -jinv * rh.transpose());
        let jb = blocks(rh, zero, zero, jinv);
        (ja, jb)
    }

    fn retract(&self, d: &SVector<f64, 6>) -> Self {
        let (dt, dphi) = split(d);
        let mut rotation = self.rotation * UnitQuaternion::from_scaled_axis(dphi);
        rotation.renormalize();
        Isometry3::from_parts(Translation3::from(self.translation.vector + self.rotation * dt), rotation)
    }

    fn position(&self) -> Vector3<f64> {
        self.translation.vector
    }

    fn rotation_angle(a: &Self, b: &Self) -> f64 {
        a.rotation.angle_to(&b.rotation)
    }

    /// g2o's EDGE_SE3:QUAT residual is (t_δ, q_δ.xyz) of δ = z⁻¹ · h, the quaternion
    /// taken with w ≥ 0: t_δ = R_zᵀ (t_h − t_z), and q_δ.xyz = sin(θ/2)·axis =
    /// ½ log(R_zᵀ R_h) to first order. So it is J r with J = diag(R_zᵀ, ½ I) to first
    /// order in the rotation residual, of covariance J R Jᵀ.
    fn between_factor_covariance(z: &Self, r: &SMatrix<f64, 6, 6>) -> SMatrix<f64, 6, 6> {
        let zero = Matrix3::zeros();
        let j = blocks(z.rotation.to_rotation_matrix().into_inner().transpose(), zero, zero, 0.5 * Matrix3::identity());
        j * r * j.transpose()
    }

    fn fields(x: &Self) -> Vec<f64> {
        let (t, q) = (x.translation.vector, x.rotation.quaternion());
        vec![t.x, t.y, t.z, q.i, q.j, q.k, q.w]
    }
}

/// The poses x_0 … x_N reached by chaining `motions` from `start`: x_i = x_{i−1} · z_i.
pub fn chain<P: GraphPose<D>, const D: usize>(start: &P, motions: &[P]) -> Vec<P> {
    let mut poses = Vec::with_capacity(motions.len() + 1);
    poses.push(*start);
    for z in motions {
        let next = P::compose(poses.last().expect("starts with one pose"), z);
        poses.push(next);
    }
    poses
}

/// The loop closure s* from x_0 to x_N and its covariance S.
#[derive(Clone, Debug)]
pub struct LoopClosure<P = Pose2, const D: usize = 3> {
    /// s*, the motion from the first pose to the last.
    pub motion: P,
    /// S.
    pub covariance: SMatrix<f64, D, D>,
}

/// Eq. 17's problem: x_0, the measured motions z_i with their covariances R_i,
/// and an optional loop closure.
#[derive(Clone, Debug)]
pub struct PoseGraph<P = Pose2, const D: usize = 3> {
    /// x_0, held fixed.
    pub start: P,
    /// z_1 … z_N.
    pub motions: Vec<P>,
    /// R_1 … R_N.
    pub covariances: Vec<SMatrix<f64, D, D>>,
    /// s* and S; without it the optimum is the dead-reckoned chain.
    pub closure: Option<LoopClosure<P, D>>,
    /// A_1 … A_N, how each motion's error carries over to the next (see the module
    /// docs; A_1 multiplies no residual and must be zero), or empty: independent
    /// errors, Eq. 17 as the paper writes it.
    pub carry_over: Vec<SMatrix<f64, D, D>>,
}

/// Eq. 17's problem on SE(3).
pub type PoseGraph3 = PoseGraph<Pose3, 6>;

/// What [`solve`] found.
#[derive(Clone, Debug)]
pub struct Solution<P = Pose2> {
    /// x_0 … x_N.
    pub poses: Vec<P>,
    /// The value of Eq. 17 at `poses`.
    pub cost: f64,
    /// Gauss–Newton steps taken (accepted or not).
    pub iterations: usize,
    /// Why the iteration stopped.
    pub stop: Stop,
}

/// Why [`solve`] stopped.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Stop {
    /// The last accepted step moved no coordinate by more than 1e-12 (m or rad), or
    /// the Gauss–Newton step's predicted decrease ½ δᵀHδ was below what the cost can
    /// resolve in f64 (1e-12 · (1 + cost)): `poses` is the optimum.
    Converged,
    /// Halving the step to a millionth still raised the cost while the step predicted a
    /// decrease the cost can resolve: `poses` is the last accepted point, not the optimum.
    LineSearchFailed {
        /// ½ δᵀHδ, the decrease the full step predicted.
        predicted_decrease: f64,
    },
    /// The iteration limit was reached while steps still moved the poses.
    IterationLimit,
}

impl Stop {
    /// Whether `poses` is the optimum.
    pub fn converged(&self) -> bool {
        *self == Stop::Converged
    }
}

/// How [`solve_with`] iterates.
#[derive(Clone, Copy, Debug)]
pub struct SolveOptions {
    /// The most Gauss–Newton steps.
    pub max_iterations: usize,
    /// The smallest fraction of a step the line search tries before it gives up.
    pub min_step_fraction: f64,
}

impl Default for SolveOptions {
    /// 100 steps, each halved down to 1e-6 of its length.
    fn default() -> Self {
        Self { max_iterations: 100, min_step_fraction: 1e-6 }
    }
}

/// R⁻¹ by Cholesky, or an error naming the edge.
fn information<const D: usize>(r: &SMatrix<f64, D, D>, what: &str) -> Result<SMatrix<f64, D, D>, GraphError> {
    r.cholesky()
        .map(|c| c.inverse())
        .filter(|w| w.iter().all(|v| v.is_finite()))
        .ok_or_else(|| GraphError(format!("the covariance of {what} is not positive definite: {r:?}")))
}

/// The information matrices R_i⁻¹ of the motions and S⁻¹ of the closure, if any.
type Information<const D: usize> = (Vec<SMatrix<f64, D, D>>, Option<SMatrix<f64, D, D>>);

impl<P: GraphPose<D>, const D: usize> PoseGraph<P, D> {
    fn check(&self) -> Result<Information<D>, GraphError> {
        if self.motions.len() != self.covariances.len() {
            return Err(GraphError(format!(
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
        if !self.carry_over.is_empty() {
            if self.carry_over.len() != self.motions.len() {
                return Err(GraphError(format!(
                    "{} motions but {} carry-over terms",
                    self.motions.len(),
                    self.carry_over.len()
                )));
            }
            if self.carry_over[0].iter().any(|v| *v != 0.0) || self.carry_over.iter().flatten().any(|v| !v.is_finite())
            {
                return Err(GraphError(
                    "the carry-over terms must be finite, and the first zero (no motion precedes it)".into(),
                ));
            }
        }
        Ok((w, ws))
    }

    /// The whitened residual of motion i (from 0): w_i = r_i − A_i r_{i−1} (r_i alone
    /// without carry-over), given the plain residuals `r`.
    fn whitened(&self, r: &[SVector<f64, D>], i: usize) -> SVector<f64, D> {
        match self.carry_over.get(i) {
            Some(a) if i > 0 => r[i] - a * r[i - 1],
            _ => r[i],
        }
    }

    /// The value of Eq. 17 at `poses` (x_0 … x_N).
    pub fn cost(&self, poses: &[P]) -> Result<f64, GraphError> {
        let (w, ws) = self.check()?;
        Ok(self.cost_with(poses, &w, ws.as_ref()))
    }

    fn cost_with(&self, poses: &[P], w: &[SMatrix<f64, D, D>], ws: Option<&SMatrix<f64, D, D>>) -> f64 {
        let r: Vec<_> =
            self.motions.iter().enumerate().map(|(i, z)| P::residual(&poses[i], &poses[i + 1], z)).collect();
        let chain: f64 = (0..r.len())
            .map(|i| {
                let v = self.whitened(&r, i);
                (v.transpose() * w[i] * v)[0]
            })
            .sum();
        let closure = match (&self.closure, ws) {
            (Some(l), Some(ws)) => {
                let r = P::residual(&poses[0], poses.last().expect("non-empty"), &l.motion);
                (r.transpose() * ws * r)[0]
            }
            _ => 0.0,
        };
        chain + closure
    }

    /// The problem in g2o's text format: a vertex per pose of the dead-reckoned
    /// chain (the initial values), one edge per motion and one for the loop closure
    /// from x_0 to x_N, each with its measurement and the upper triangle of the
    /// information (J R Jᵀ)⁻¹ of [`GraphPose::between_factor_covariance`], row by row,
    /// and `FIX 0` last (g2o reads it anywhere; GTSAM's `readG2o` reads no edge after
    /// it). `VERTEX_SE2`/`EDGE_SE2` on SE(2); `VERTEX_SE3:QUAT`/`EDGE_SE3:QUAT` (x y z
    /// qx qy qz qw, the information in g2o's order: translation, then rotation) on SE(3).
    pub fn to_g2o(&self) -> Result<String, GraphError> {
        if !self.carry_over.is_empty() {
            return Err(GraphError(
                "errors that carry over from motion to motion couple three poses a term, which g2o's between \
                 edges cannot hold: write the graph with to_carry_over_text"
                    .into(),
            ));
        }
        let line = |x: &P| P::fields(x).iter().map(f64::to_string).collect::<Vec<_>>().join(" ");
        let mut out = String::new();
        for (i, x) in chain(&self.start, &self.motions).iter().enumerate() {
            out += &format!("{} {i} {}\n", P::G2O_VERTEX, line(x));
        }
        let mut edge = |from: usize, to: usize, z: &P, r: &SMatrix<f64, D, D>| -> Result<(), GraphError> {
            let info = P::between_factor_covariance(z, r).try_inverse().ok_or_else(|| {
                GraphError(format!("the covariance of the motion from pose {from} to {to} is singular"))
            })?;
            let upper: Vec<String> =
                (0..D).flat_map(|a| (a..D).map(move |b| (a, b))).map(|(a, b)| info[(a, b)].to_string()).collect();
            out += &format!("{} {from} {to} {} {}\n", P::G2O_EDGE, line(z), upper.join(" "));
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

impl<P: GraphPose<D>, const D: usize> PoseGraph<P, D> {
    /// The problem with carried-over errors in dice's line format, which g2o's between
    /// edges cannot hold (each term couples three poses), for another solver to read:
    ///
    /// - `VERTEX i FIELDS`: pose i of the dead-reckoned chain, the initial values (x y θ
    ///   on SE(2); x y z qx qy qz qw on SE(3), world from body);
    /// - `MOTION i FIELDS R A`: motion i (from 1, pose i − 1 to pose i), the measured
    ///   motion z_i, then R_i and A_i, each D×D row by row;
    /// - `CLOSURE 0 N FIELDS S`: the loop closure s* from pose 0 to pose N and S;
    /// - `FIX 0`: pose 0 held.
    ///
    /// The cost is ‖r_1‖²_{R_1} + Σ_{i≥2} ‖r_i − A_i r_{i−1}‖²_{R_i} + ‖r_s‖²_S with dice's
    /// residual r = h(a, b) ⊖ z ([`GraphPose::residual`]: on SE(2) (t_h − t_z, θ_h − θ_z),
    /// on SE(3) (t_h − t_z, log(R_zᵀ R_h))).
    pub fn to_carry_over_text(&self) -> String {
        let numbers = |v: &[f64]| v.iter().map(f64::to_string).collect::<Vec<_>>().join(" ");
        let matrix = |m: &SMatrix<f64, D, D>| numbers(&m.transpose().iter().copied().collect::<Vec<_>>());
        let mut out = String::new();
        for (i, x) in chain(&self.start, &self.motions).iter().enumerate() {
            out += &format!("VERTEX {i} {}\n", numbers(&P::fields(x)));
        }
        let zero = SMatrix::<f64, D, D>::zeros();
        for (i, (z, r)) in self.motions.iter().zip(&self.covariances).enumerate() {
            let a = self.carry_over.get(i).unwrap_or(&zero);
            out += &format!("MOTION {} {} {} {}\n", i + 1, numbers(&P::fields(z)), matrix(r), matrix(a));
        }
        if let Some(c) = &self.closure {
            out += &format!(
                "CLOSURE 0 {} {} {}\n",
                self.motions.len(),
                numbers(&P::fields(&c.motion)),
                matrix(&c.covariance)
            );
        }
        out + "FIX 0\n"
    }
}

/// Solves Eq. 17 by Gauss–Newton from the dead-reckoned chain, with a halving
/// line search on the cost ([`SolveOptions::default`]); [`Solution::stop`] says whether
/// it converged.
pub fn solve<P: GraphPose<D>, const D: usize>(graph: &PoseGraph<P, D>) -> Result<Solution<P>, GraphError> {
    solve_with(graph, SolveOptions::default())
}

/// [`solve`] with other limits: stops when a step changes no coordinate by more than
/// 1e-12 (m or rad), when the line search fails, or after `max_iterations` steps.
pub fn solve_with<P: GraphPose<D>, const D: usize>(
    graph: &PoseGraph<P, D>,
    options: SolveOptions,
) -> Result<Solution<P>, GraphError> {
    let (w, ws) = graph.check()?;
    let n = graph.motions.len();
    let mut poses = chain(&graph.start, &graph.motions);
    let mut cost = graph.cost_with(&poses, &w, ws.as_ref());
    let mut iterations = 0;
    let mut stop = if n == 0 { Stop::Converged } else { Stop::IterationLimit };
    while iterations < options.max_iterations && n > 0 {
        iterations += 1;
        // Normal equations over x_1 … x_N (pose k + 1 is index k): h[k][j] = H_{k,k+j}
        // for j = 0, 1, 2 (block-pentadiagonal), right-hand side −g.
        let mut h = vec![[SMatrix::<f64, D, D>::zeros(); BANDWIDTH + 1]; n];
        let mut g = vec![SVector::<f64, D>::zeros(); n];
        let r: Vec<_> = (0..n).map(|i| P::residual(&poses[i], &poses[i + 1], &graph.motions[i])).collect();
        let jac: Vec<_> = (0..n).map(|i| P::jacobians(&poses[i], &poses[i + 1], &graph.motions[i])).collect();
        for i in 0..n {
            // Motion i joins poses i and i + 1 (indices i − 1 and i; pose 0 is fixed). Its
            // term w_i = r_i − A_i r_{i−1} also reads motion i − 1's poses i − 1 and i.
            let (ja, jb) = jac[i];
            let mut terms: Vec<(usize, SMatrix<f64, D, D>)> = vec![(i, jb)];
            match graph.carry_over.get(i).filter(|_| i > 0) {
                Some(carry) => {
                    let (ja_prev, jb_prev) = jac[i - 1];
                    terms.push((i - 1, ja - carry * jb_prev));
                    if i > 1 {
                        terms.push((i - 2, -carry * ja_prev));
                    }
                }
                None if i > 0 => terms.push((i - 1, ja)),
                None => {}
            }
            add_term(&mut h, &mut g, &terms, &w[i], &graph.whitened(&r, i));
        }
        if let (Some(l), Some(ws)) = (&graph.closure, &ws) {
            let r = P::residual(&poses[0], &poses[n], &l.motion);
            let (_, jb) = P::jacobians(&poses[0], &poses[n], &l.motion);
            add_term(&mut h, &mut g, &[(n - 1, jb)], ws, &r);
        }
        let step = solve_block_banded(&h, &g.iter().map(|v| -v).collect::<Vec<_>>())
            .ok_or_else(|| GraphError("the normal equations of Eq. 17 are singular".into()))?;
        let largest = step.iter().map(|d| d.amax()).fold(0.0, f64::max);
        // With H δ = −g, the quadratic model's decrease along the full step is −gᵀδ − ½ δᵀHδ = −½ gᵀδ.
        let predicted_decrease = -0.5 * g.iter().zip(&step).map(|(g, d)| g.dot(d)).sum::<f64>();
        // Halve the step until the cost does not rise (Gauss–Newton can overshoot far from the optimum).
        let mut t = 1.0;
        let accepted = loop {
            let trial: Vec<P> = std::iter::once(poses[0])
                .chain(poses[1..].iter().zip(&step).map(|(x, d)| x.retract(&(d * t))))
                .collect();
            let trial_cost = graph.cost_with(&trial, &w, ws.as_ref());
            if trial_cost <= cost {
                break Some((trial, trial_cost));
            }
            t *= 0.5;
            if t < options.min_step_fraction {
                break None;
            }
        };
        let Some((trial, trial_cost)) = accepted else {
            stop = if predicted_decrease <= 1e-12 * (1.0 + cost) {
                Stop::Converged
            } else {
                Stop::LineSearchFailed { predicted_decrease }
            };
            break;
        };
        poses = trial;
        cost = trial_cost;
        if t * largest < 1e-12 {
            stop = Stop::Converged;
            break;
        }
    }
    Ok(Solution { poses, cost, iterations, stop })
}

/// Block bands above the diagonal of the normal matrix: a whitened residual reads three
/// consecutive poses (two without carry-over).
const BANDWIDTH: usize = 2;

/// Adds one term ‖v‖²_W of the cost to the normal equations: its Jacobians `terms`
/// (unknown index, ∂v/∂δ_index) give H_{jk} += J_jᵀ W J_k, stored upper (h[j][k − j],
/// j ≤ k), and g_j += J_jᵀ W v.
fn add_term<const D: usize>(
    h: &mut [[SMatrix<f64, D, D>; BANDWIDTH + 1]],
    g: &mut [SVector<f64, D>],
    terms: &[(usize, SMatrix<f64, D, D>)],
    w: &SMatrix<f64, D, D>,
    v: &SVector<f64, D>,
) {
    for &(j, jj) in terms {
        g[j] += jj.transpose() * w * v;
        for &(k, jk) in terms.iter().filter(|(k, _)| *k >= j) {
            h[j][k - j] += jj.transpose() * w * jk;
        }
    }
}

/// Solves H x = b for a symmetric positive-definite block-banded H (h[k][j] = H_{k,k+j},
/// j ≤ [`BANDWIDTH`]) by banded block Cholesky H = L Lᵀ: for each block row k,
/// L_{kj} = (H_{jk}ᵀ − Σ_{m<j} L_{km} L_{jm}ᵀ) L_{jj}⁻ᵀ for k − BANDWIDTH ≤ j < k, and
/// L_{kk} = chol(H_{kk} − Σ_{m<k} L_{km} L_{km}ᵀ); then L y = b forward and Lᵀ x = y
/// back. O(N) blocks; for a block-tridiagonal H it is the block Thomas algorithm.
fn solve_block_banded<const D: usize>(
    h: &[[SMatrix<f64, D, D>; BANDWIDTH + 1]],
    b: &[SVector<f64, D>],
) -> Option<Vec<SVector<f64, D>>> {
    let n = h.len();
    // l[k][d] = L_{k,k−d} for d = 0 … BANDWIDTH (zero where k − d < 0).
    let mut l = vec![[SMatrix::<f64, D, D>::zeros(); BANDWIDTH + 1]; n];
    let below = |l: &[[SMatrix<f64, D, D>; BANDWIDTH + 1]], k: usize, j: usize| l[k][k - j];
    for k in 0..n {
        let first = k.saturating_sub(BANDWIDTH);
        for j in first..k {
            let mut m = h[j][k - j].transpose();
            for q in first..j {
                m -= below(&l, k, q) * below(&l, j, q).transpose();
            }
            // X L_jjᵀ = m ⇔ L_jj Xᵀ = mᵀ.
            l[k][k - j] = l[j][0].solve_lower_triangular(&m.transpose())?.transpose();
        }
        let mut d = h[k][0];
        for q in first..k {
            d -= below(&l, k, q) * below(&l, k, q).transpose();
        }
        l[k][0] = d.cholesky()?.l();
    }
    let mut y = vec![SVector::<f64, D>::zeros(); n];
    for k in 0..n {
        let mut rhs = b[k];
        for (q, yq) in y.iter().enumerate().take(k).skip(k.saturating_sub(BANDWIDTH)) {
            rhs -= below(&l, k, q) * yq;
        }
        y[k] = l[k][0].solve_lower_triangular(&rhs)?;
    }
    let mut x = vec![SVector::<f64, D>::zeros(); n];
    for k in (0..n).rev() {
        let mut rhs = y[k];
        for (j, xj) in x.iter().enumerate().take(n.min(k + BANDWIDTH + 1)).skip(k + 1) {
            rhs -= below(&l, j, k).transpose() * xj;
        }
        x[k] = l[k][0].tr_solve_lower_triangular(&rhs)?;
    }
    Some(x)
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
            let turned = Pose2::between_factor_covariance(&z, &r);
            let (d1, d2) =
                (dice.dot(&(r.try_inverse().unwrap() * dice)), g2o.dot(&(turned.try_inverse().unwrap() * g2o)));
            assert!((d1 - d2).abs() < 1e-9 * d1.max(1.0), "{d1} vs {d2}");
        }
    }

    #[test]
    fn jacobians_match_finite_differences() {
        let (a, b) = ([0.4, -0.2, 1.1], [1.0, 0.7, -2.8]);
        let (ja, jb) = Pose2::jacobians(&a, &b, &[0.0; 3]);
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
            let da = (Pose2::residual(&ap, &b, &z) - Pose2::residual(&am, &b, &z)) / (2.0 * h);
            let db = (Pose2::residual(&a, &bp, &z) - Pose2::residual(&a, &bm, &z)) / (2.0 * h);
            assert!((da - ja.column(k)).amax() < 1e-8, "∂/∂a_{k}: {da} vs {}", ja.column(k));
            assert!((db - jb.column(k)).amax() < 1e-8, "∂/∂b_{k}: {db} vs {}", jb.column(k));
        }
    }

    #[test]
    fn banded_solve_matches_a_dense_solve() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let n = 7;
        // Random SPD block-banded matrices: JᵀJ + I of random J whose rows read two
        // consecutive blocks (tridiagonal) or three (pentadiagonal).
        for reach in [2, 3] {
            let mut dense = DMatrix::<f64>::identity(3 * n, 3 * n);
            for k in 0..n {
                let j = DMatrix::<f64>::from_fn(3, 3 * n, |_, col| {
                    if (k..k + reach).contains(&(col / 3)) { rng.random_range(-1.0..1.0) } else { 0.0 }
                });
                dense += j.transpose() * j;
            }
            let h: Vec<[Matrix3<f64>; BANDWIDTH + 1]> = (0..n)
                .map(|k| {
                    std::array::from_fn(|d| {
                        if k + d < n {
                            dense.fixed_view::<3, 3>(3 * k, 3 * (k + d)).into_owned()
                        } else {
                            Matrix3::zeros()
                        }
                    })
                })
                .collect();
            let b: Vec<Vector3<f64>> = (0..n).map(|_| Vector3::new(rng.random(), rng.random(), rng.random())).collect();
            let x = solve_block_banded(&h, &b).unwrap();
            let rhs = DMatrix::from_iterator(3 * n, 1, b.iter().flat_map(|v| v.iter().copied()));
            let want = dense.lu().solve(&rhs).unwrap();
            for k in 0..n {
                for i in 0..3 {
                    assert!((x[k][i] - want[3 * k + i]).abs() < 1e-10, "reach {reach}");
                }
            }
        }
    }

    /// `graph` with random carry-over terms A_2 … A_N (spectral radius below one).
    fn with_carry_over(mut graph: PoseGraph, seed: u64) -> PoseGraph {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n = graph.motions.len();
        graph.carry_over = (0..n)
            .map(|i| if i == 0 { Matrix3::zeros() } else { Matrix3::from_fn(|_, _| rng.random_range(-0.3..0.3)) })
            .collect();
        graph
    }

    #[test]
    fn carried_over_errors_cost_the_dense_density_of_the_stacked_residuals() {
        let (graph, truth) = noisy_loop(12, 4);
        let graph = with_carry_over(graph, 5);
        let n = graph.motions.len();
        // At poses off the optimum: the stacked residuals r (3N) against the covariance
        // the model implies, M D Mᵀ with M = (I − 𝒜)⁻¹ (𝒜: A_i on the block below the diagonal).
        let poses: Vec<Pose2> = truth.iter().map(|p| [p[0] + 0.01 * p[1], p[1] - 0.02, p[2] + 0.01]).collect();
        let r = DMatrix::from_iterator(
            3 * n,
            1,
            (0..n).flat_map(|i| {
                GraphPose::residual(&poses[i], &poses[i + 1], &graph.motions[i]).iter().copied().collect::<Vec<_>>()
            }),
        );
        let mut lower = DMatrix::<f64>::identity(3 * n, 3 * n);
        let mut d = DMatrix::<f64>::zeros(3 * n, 3 * n);
        for i in 0..n {
            d.view_mut((3 * i, 3 * i), (3, 3)).copy_from(&graph.covariances[i]);
            if i > 0 {
                lower.view_mut((3 * i, 3 * (i - 1)), (3, 3)).copy_from(&(-graph.carry_over[i]));
            }
        }
        let m = lower.try_inverse().unwrap();
        let sigma = &m * d * m.transpose();
        let chain = (r.transpose() * sigma.try_inverse().unwrap() * &r)[0];
        let closure = graph.closure.as_ref().unwrap();
        let rc = GraphPose::residual(&poses[0], &poses[n], &closure.motion);
        let want = chain + (rc.transpose() * closure.covariance.try_inverse().unwrap() * rc)[0];
        let got = graph.cost(&poses).unwrap();
        assert!((got - want).abs() < 1e-9 * want.abs(), "{got} against {want}");
    }

    #[test]
    fn with_carry_over_the_solution_is_a_stationary_point_and_zero_carry_over_is_eq_17() {
        let (graph, _) = noisy_loop(40, 1);
        let carried = with_carry_over(graph.clone(), 2);
        let sol = solve(&carried).unwrap();
        assert!(sol.stop.converged());
        assert_stationary(&carried, &sol);
        assert!(carried.to_g2o().unwrap_err().0.contains("g2o's between edges cannot hold"));
        let plain = solve(&graph).unwrap();
        // The correlated model spreads the closure's correction otherwise.
        let moved =
            sol.poses.iter().zip(&plain.poses).map(|(a, b)| (a[0] - b[0]).hypot(a[1] - b[1])).fold(0.0, f64::max);
        assert!(moved > 1e-4, "{moved}");
        let zero = PoseGraph { carry_over: vec![Matrix3::zeros(); graph.motions.len()], ..graph.clone() };
        let same = solve(&zero).unwrap();
        for (a, b) in same.poses.iter().zip(&plain.poses) {
            assert!((0..3).all(|k| (a[k] - b[k]).abs() < 1e-12), "{a:?} against {b:?}");
        }
        // A first carry-over term, or one of another length, is refused.
        let first = PoseGraph { carry_over: vec![Matrix3::identity(); graph.motions.len()], ..graph.clone() };
        assert!(solve(&first).unwrap_err().0.contains("the first zero"));
        let short = PoseGraph { carry_over: vec![Matrix3::zeros(); 3], ..graph };
        assert!(solve(&short).unwrap_err().0.contains("carry-over terms"));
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
        (PoseGraph { start: truth[0], motions, covariances, closure, carry_over: vec![] }, truth)
    }

    /// Central differences of Eq. 17 along every retraction coordinate of x_1 … x_N
    /// vanish at `sol` (relative to the scale of the cost's curvature there).
    fn assert_stationary<P: GraphPose<D>, const D: usize>(graph: &PoseGraph<P, D>, sol: &Solution<P>) {
        let h = 1e-7;
        for i in 1..sol.poses.len() {
            for k in 0..D {
                let e = SVector::<f64, D>::from_fn(|j, _| if j == k { h } else { 0.0 });
                let mut p = sol.poses.clone();
                p[i] = sol.poses[i].retract(&e);
                let up = graph.cost(&p).unwrap();
                p[i] = sol.poses[i].retract(&-e);
                let down = graph.cost(&p).unwrap();
                let grad = (up - down) / (2.0 * h);
                let curvature = (up + down - 2.0 * sol.cost) / (h * h);
                assert!(
                    grad.abs() < 1e-4 * curvature.abs().max(1.0),
                    "pose {i} coordinate {k}: gradient {grad}, curvature {curvature}"
                );
            }
        }
    }

    #[test]
    fn the_solution_is_a_stationary_point_of_eq_17() {
        let (graph, truth) = noisy_loop(40, 1);
        let sol = solve(&graph).unwrap();
        assert_stationary(&graph, &sol);
        // The tight loop closure pulls the last pose onto the truth, far from where dead reckoning ends.
        let last = sol.poses.last().unwrap();
        let open = *chain(&graph.start, &graph.motions).last().unwrap();
        assert!((last[0] - truth[40][0]).hypot(last[1] - truth[40][1]) < 1e-3);
        assert!((open[0] - truth[40][0]).hypot(open[1] - truth[40][1]) > 1e-2);
    }

    #[test]
    fn the_solver_says_why_it_stopped() {
        let (graph, _) = noisy_loop(40, 1);
        assert_eq!(solve(&graph).unwrap().stop, Stop::Converged);
        // One step is not the optimum of a curved problem.
        let one = solve_with(&graph, SolveOptions { max_iterations: 1, ..SolveOptions::default() }).unwrap();
        assert_eq!((one.stop, one.iterations), (Stop::IterationLimit, 1));
        assert!(one.cost < graph.cost(&chain(&graph.start, &graph.motions)).unwrap());
    }

    /// A planar pose whose Jacobians have the wrong sign: every Gauss–Newton step it
    /// gives points uphill, so no fraction of it lowers the cost.
    #[derive(Clone, Copy, Debug, PartialEq)]
    struct UphillPose(Pose2);

    impl GraphPose<3> for UphillPose {
        const MOTION: &'static str = Pose2::MOTION;
        const G2O_VERTEX: &'static str = Pose2::G2O_VERTEX;
        const G2O_EDGE: &'static str = Pose2::G2O_EDGE;
        fn between(a: &Self, b: &Self) -> Self {
            UphillPose(Pose2::between(&a.0, &b.0))
        }
        fn compose(a: &Self, z: &Self) -> Self {
            UphillPose(Pose2::compose(&a.0, &z.0))
        }
        fn residual(a: &Self, b: &Self, z: &Self) -> Vector3<f64> {
            Pose2::residual(&a.0, &b.0, &z.0)
        }
        fn jacobians(a: &Self, b: &Self, z: &Self) -> (Matrix3<f64>, Matrix3<f64>) {
            let (ja, jb) = Pose2::jacobians(&a.0, &b.0, &z.0);
            (-ja, -jb)
        }
        fn retract(&self, step: &Vector3<f64>) -> Self {
            UphillPose(self.0.retract(step))
        }
        fn position(&self) -> Vector3<f64> {
            self.0.position()
        }
        fn rotation_angle(a: &Self, b: &Self) -> f64 {
            Pose2::rotation_angle(&a.0, &b.0)
        }
        fn between_factor_covariance(z: &Self, r: &Matrix3<f64>) -> Matrix3<f64> {
            Pose2::between_factor_covariance(&z.0, r)
        }
        fn fields(x: &Self) -> Vec<f64> {
            Pose2::fields(&x.0)
        }
    }

    #[test]
    fn a_failed_line_search_is_reported_with_the_last_accepted_poses() {
        let (graph, _) = noisy_loop(40, 1);
        let uphill = PoseGraph {
            start: UphillPose(graph.start),
            motions: graph.motions.iter().copied().map(UphillPose).collect(),
            covariances: graph.covariances.clone(),
            closure: graph
                .closure
                .as_ref()
                .map(|l| LoopClosure { motion: UphillPose(l.motion), covariance: l.covariance }),
            carry_over: vec![],
        };
        let start = chain(&uphill.start, &uphill.motions);
        let cost0 = uphill.cost(&start).unwrap();
        let sol = solve(&uphill).unwrap();
        match sol.stop {
            Stop::LineSearchFailed { predicted_decrease } => assert!(predicted_decrease > 1e-3 * cost0),
            other => panic!("an uphill step was taken: {other:?}, cost {} from {cost0}", sol.cost),
        }
        assert!(!sol.stop.converged());
        assert_eq!((sol.poses, sol.cost, sol.iterations), (start, cost0, 1), "the last accepted poses: the start");
        // The same problem with the true Jacobians is solved.
        assert!(solve(&graph).unwrap().stop.converged());
    }

    #[test]
    fn without_a_loop_closure_the_solution_is_the_dead_reckoned_chain() {
        let (mut graph, _) = noisy_loop(30, 2);
        graph.closure = None;
        let sol = solve(&graph).unwrap();
        let chain = chain(&graph.start, &graph.motions);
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
            carry_over: vec![],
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

    /// A random pose in space: a position in the cube of side 4 m, any rotation.
    fn random_pose3(rng: &mut ChaCha8Rng) -> Pose3 {
        let mut v = || rng.random_range(-2.0..2.0);
        Pose3::new(Vector3::new(v(), v(), v()), Vector3::new(v(), v(), v()) * 0.8)
    }

    /// A random 6×6 covariance, L Lᵀ with L lower-triangular of diagonal `scale`-sized.
    fn random_covariance6(rng: &mut ChaCha8Rng, scale: f64) -> SMatrix<f64, 6, 6> {
        let mut l = SMatrix::<f64, 6, 6>::zeros();
        for i in 0..6 {
            for j in 0..i {
                l[(i, j)] = rng.random_range(-0.3..0.3) * scale;
            }
            l[(i, i)] = rng.random_range(0.5..1.5) * scale;
        }
        l * l.transpose()
    }

    #[test]
    fn se3_jacobians_match_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for _ in 0..20 {
            // z far from h, so the inverse right Jacobian of a large rotation residual is tested too.
            let (a, b, z) = (random_pose3(&mut rng), random_pose3(&mut rng), random_pose3(&mut rng));
            let (ja, jb) = Pose3::jacobians(&a, &b, &z);
            let h = 1e-6;
            for k in 0..6 {
                let e = SVector::<f64, 6>::from_fn(|i, _| if i == k { h } else { 0.0 });
                let da =
                    (Pose3::residual(&a.retract(&e), &b, &z) - Pose3::residual(&a.retract(&-e), &b, &z)) / (2.0 * h);
                let db =
                    (Pose3::residual(&a, &b.retract(&e), &z) - Pose3::residual(&a, &b.retract(&-e), &z)) / (2.0 * h);
                assert!((da - ja.column(k)).amax() < 1e-6, "∂/∂a_{k}: {da} vs {}", ja.column(k));
                assert!((db - jb.column(k)).amax() < 1e-6, "∂/∂b_{k}: {db} vs {}", jb.column(k));
            }
        }
    }

    /// g2o's EDGE_SE3:QUAT residual by 4×4 homogeneous matrices: (t, q.xyz) of z⁻¹ a⁻¹ b, w ≥ 0.
    fn g2o_se3_residual(a: &Pose3, b: &Pose3, z: &Pose3) -> SVector<f64, 6> {
        let m =
            z.to_homogeneous().try_inverse().unwrap() * a.to_homogeneous().try_inverse().unwrap() * b.to_homogeneous();
        let q = UnitQuaternion::from_matrix(&m.fixed_view::<3, 3>(0, 0).into_owned());
        let s = if q.w < 0.0 { -1.0 } else { 1.0 };
        SVector::<f64, 6>::new(m[(0, 3)], m[(1, 3)], m[(2, 3)], s * q.i, s * q.j, s * q.k)
    }

    #[test]
    fn the_se3_between_factor_objective_is_dices_near_the_measurement() {
        // For poses whose motion is within a few hundredths of z, g2o's χ² under the turned
        // covariance equals dice's Mahalanobis distance up to sin(θ/2)/(θ/2) − 1 = O(θ²).
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        for _ in 0..50 {
            let (a, z) = (random_pose3(&mut rng), random_pose3(&mut rng));
            let mut small = || rng.random_range(-0.03..0.03);
            let wobble = Pose3::new(Vector3::new(small(), small(), small()), Vector3::new(small(), small(), small()));
            let b = a * z * wobble;
            let r = random_covariance6(&mut rng, 0.01);
            let dice = Pose3::residual(&a, &b, &z);
            let g2o = g2o_se3_residual(&a, &b, &z);
            let turned = Pose3::between_factor_covariance(&z, &r);
            let d1 = dice.dot(&(r.try_inverse().unwrap() * dice));
            let d2 = g2o.dot(&(turned.try_inverse().unwrap() * g2o));
            assert!((d1 - d2).abs() < 1e-3 * d1, "{d1} vs {d2}");
        }
    }

    /// A planar pose as a pose in space: (x, y, 0), the yaw about z.
    fn embed(p: &Pose2) -> Pose3 {
        Pose3::new(Vector3::new(p[0], p[1], 0.0), Vector3::new(0.0, 0.0, p[2]))
    }

    /// A planar covariance in the 6-DoF order (x, y, z, rx, ry, rz), `out` on z, rx and ry.
    fn embed_covariance(r: &Matrix3<f64>, out: f64) -> SMatrix<f64, 6, 6> {
        let index = [0, 1, 5];
        let mut m = SMatrix::<f64, 6, 6>::from_diagonal_element(out);
        for i in 0..3 {
            for j in 0..3 {
                m[(index[i], index[j])] = r[(i, j)];
            }
        }
        m
    }

    #[test]
    fn a_planar_loop_solved_on_se3_is_the_se2_solution_with_and_without_carry_over() {
        let (plain, _) = noisy_loop(40, 1);
        for graph in [plain.clone(), with_carry_over(plain, 6)] {
            let planar = solve(&graph).unwrap();
            let spatial = solve(&PoseGraph3 {
                start: embed(&graph.start),
                motions: graph.motions.iter().map(embed).collect(),
                covariances: graph.covariances.iter().map(|r| embed_covariance(r, 1e-4)).collect(),
                closure: graph.closure.as_ref().map(|l| LoopClosure {
                    motion: embed(&l.motion),
                    covariance: embed_covariance(&l.covariance, 1e-8),
                }),
                // The planar A on (x, y, yaw); the errors out of the plane carry nothing over.
                carry_over: graph.carry_over.iter().map(|a| embed_covariance(a, 0.0)).collect(),
            })
            .unwrap();
            assert!((planar.cost - spatial.cost).abs() < 1e-9 * planar.cost, "{} vs {}", planar.cost, spatial.cost);
            for (p, s) in planar.poses.iter().zip(&spatial.poses) {
                assert!((s.translation.vector - Vector3::new(p[0], p[1], 0.0)).amax() < 1e-9, "{p:?} vs {s}");
                assert!(s.rotation.angle_to(&embed(p).rotation) < 1e-9, "{p:?} vs {s}");
            }
        }
    }

    /// A helix through space with a tilting camera, its noisy 6-DoF motions and random covariances.
    fn noisy_loop3(n: usize, seed: u64) -> (PoseGraph3, Vec<Pose3>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let truth: Vec<Pose3> = (0..=n)
            .map(|i| {
                let a = std::f64::consts::TAU * i as f64 / n as f64;
                Pose3::new(
                    Vector3::new(a.cos(), 0.7 * a.sin(), 0.3 * (2.0 * a).sin()),
                    Vector3::new(0.2 * a.sin(), 0.1 * a.cos(), a + 1.5),
                )
            })
            .collect();
        let mut covariances = Vec::new();
        let motions = truth
            .windows(2)
            .map(|w| {
                let s = rng.random_range(0.002..0.02);
                let r = random_covariance6(&mut rng, s);
                covariances.push(r);
                // An error drawn from R: L ε.
                let e = r.cholesky().unwrap().l() * SVector::<f64, 6>::from_fn(|_, _| rng.random_range(-1.7..1.7));
                Pose3::between(&w[0], &w[1]).retract(&e)
            })
            .collect();
        let closure = Some(LoopClosure {
            motion: Pose3::between(&truth[0], &truth[n]),
            covariance: SMatrix::<f64, 6, 6>::from_diagonal_element(1e-8),
        });
        (PoseGraph3 { start: truth[0], motions, covariances, closure, carry_over: vec![] }, truth)
    }

    #[test]
    fn the_se3_solution_is_a_stationary_point_of_eq_17() {
        let (graph, truth) = noisy_loop3(40, 2);
        let sol = solve(&graph).unwrap();
        assert_stationary(&graph, &sol);
        let (last, open) = (sol.poses[40], *chain(&graph.start, &graph.motions).last().unwrap());
        assert!((last.translation.vector - truth[40].translation.vector).norm() < 1e-3);
        assert!((open.translation.vector - truth[40].translation.vector).norm() > 1e-2);
    }

    #[test]
    fn the_se3_g2o_file_scores_the_solution_at_dices_cost() {
        // Read back the file's edges (measurement and information) and evaluate g2o's own
        // objective Σ e_gᵀ Ω e_g at dice's optimum: it is Eq. 17's value there, to the
        // first-order conversion of the rotation residual.
        let (graph, _) = noisy_loop3(30, 3);
        let sol = solve(&graph).unwrap();
        let text = graph.to_g2o().unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.iter().filter(|l| l.starts_with("VERTEX_SE3:QUAT ")).count(), 31);
        assert_eq!(lines.last(), Some(&"FIX 0"));
        let mut chi2 = 0.0;
        let mut edges = 0;
        for line in lines.iter().filter(|l| l.starts_with("EDGE_SE3:QUAT ")) {
            let f: Vec<f64> = line.split_whitespace().skip(1).map(|v| v.parse().unwrap()).collect();
            assert_eq!(f.len(), 2 + 7 + 21, "{line}");
            let (from, to) = (f[0] as usize, f[1] as usize);
            let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(f[8], f[5], f[6], f[7]));
            let z = Pose3::from_parts(Translation3::new(f[2], f[3], f[4]), q);
            let mut omega = SMatrix::<f64, 6, 6>::zeros();
            let mut k = 9;
            for i in 0..6 {
                for j in i..6 {
                    omega[(i, j)] = f[k];
                    omega[(j, i)] = f[k];
                    k += 1;
                }
            }
            let e = g2o_se3_residual(&sol.poses[from], &sol.poses[to], &z);
            chi2 += e.dot(&(omega * e));
            edges += 1;
        }
        assert_eq!(edges, 31);
        assert!((chi2 - sol.cost).abs() < 1e-3 * sol.cost, "g2o's χ² {chi2} vs Eq. 17's {}", sol.cost);
    }
}
