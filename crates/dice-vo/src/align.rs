//! Direct photometric alignment for a planar rigid motion.
//!
//! The motion ξ = (tₓ, t_y, θ) maps pixel p of the current frame to
//! W(p; ξ) = c + R(θ)(p − c) + t in the previous one (c the image centre, pixels
//! and radians). It minimises the photometric error
//!
//! E(ξ) = Σₚ r_p(ξ)²,  r_p = I_prev(W(p; ξ)) − I_cur(p),
//!
//! over the pixels whose warp lands inside the previous frame, by
//! Levenberg–Marquardt from ξ = 0 (no motion prior) on a pyramid of 2×2 means,
//! coarse to fine. The Jacobian row of r_p is ∇I_prev(W)·∂W/∂ξ with
//! ∂W/∂t = s·I (s = 2⁻ˡ at level l) and ∂W/∂θ = R′(θ)(p − c). Each step is
//! limited to two pixels of its level (a trust region, not a prior on the motion),
//! so that a flat cost on blank floor cannot fling the estimate to a far minimum.
//!
//! The Cramér–Rao covariance at the solution treats the residuals as i.i.d.
//! Gaussian: Σ = σ̂²(JᵀJ)⁻¹ with σ̂² = E/(n − 3), at full resolution. It is a
//! lower bound: it knows nothing of occluders, blur or model error, which is why
//! the paper finds it far too confident (Table I).
//!
//! A second estimate, `robust_motion`, minimises Σₚ ρ(r_p) with Tukey's biweight ρ
//! instead, by iteratively reweighted least squares from ξ = 0 on the same pyramid:
//! weights w(r) = (1 − (r/k)²)² for |r| < k, else 0, with k = 4.685 ŝ and
//! ŝ = 1.4826 · median |r| (the usual 95 % efficiency under Gaussian residuals).
//! Pixels that disagree with the rest, an occluder's, get no weight, so the
//! difference of the two estimates is how far they pulled least squares.

use nalgebra::{Matrix3, Vector3};

use crate::GreyImage;

/// The most a single Levenberg–Marquardt step may move a pixel of its level.
const MAX_STEP_PIXELS: f64 = 2.0;

/// The most reweighted least-squares iterations per level of [`Alignment::robust_motion`].
const ROBUST_ITERATIONS: usize = 20;

/// Settings of [`align`].
#[derive(Clone, Debug)]
pub struct AlignConfig {
    /// Pyramid levels, 1 meaning full resolution only.
    pub levels: usize,
    /// The most Levenberg–Marquardt iterations per level.
    pub max_iterations: usize,
    /// The least fraction of the current frame's pixels that must land in the previous one.
    pub min_overlap: f64,
}

impl Default for AlignConfig {
    fn default() -> Self {
        Self { levels: 4, max_iterations: 20, min_overlap: 0.25 }
    }
}

/// The estimated motion and what the alignment knows of its quality.
#[derive(Clone, Debug)]
pub struct Alignment {
    /// ξ = (tₓ, t_y, θ) in full-resolution pixels and radians.
    pub motion: [f64; 3],
    /// Cramér–Rao covariance of `motion`, σ̂²(JᵀJ)⁻¹.
    pub covariance: Matrix3<f64>,
    /// Root-mean-square photometric residual at the solution.
    pub rms_residual: f64,
    /// Fraction of the current frame's pixels used at the solution.
    pub overlap: f64,
    /// Levenberg–Marquardt iterations over all levels.
    pub iterations: usize,
    /// The motion estimated again, from ξ = 0 and coarse to fine on the same pyramid, by
    /// iteratively reweighted least squares with Tukey's biweight (a robust M-estimator, as
    /// DVO weights its residuals): pixels that disagree with the rest, an occluder's,
    /// get no weight. `motion − robust_motion` is how far they pulled the least-squares
    /// estimate, an estimate of its error that the two frames alone give.
    pub robust_motion: [f64; 3],
}

/// W(p; ξ) for the image centre `c`, with the translation scaled by `s`.
pub fn warp(p: (f64, f64), c: (f64, f64), motion: &[f64; 3], s: f64) -> (f64, f64) {
    let (sin, cos) = motion[2].sin_cos();
    let (dx, dy) = (p.0 - c.0, p.1 - c.1);
    (c.0 + cos * dx - sin * dy + s * motion[0], c.1 + sin * dx + cos * dy + s * motion[1])
}

/// One pyramid level: the previous frame with its gradients, and the current frame.
struct Level {
    /// (I_prev, ∂I_prev/∂x, ∂I_prev/∂y) per pixel, interleaved so that one
    /// bilinear lookup reads all three.
    previous: Vec<[f32; 3]>,
    current: GreyImage,
    /// 2⁻ˡ.
    scale: f64,
}

/// JᵀWJ, JᵀWr, Σ w r² and the number of pixels used, at `motion`.
struct Normal {
    h: Matrix3<f64>,
    b: Vector3<f64>,
    cost: f64,
    n: usize,
}

impl Level {
    fn new(previous: &GreyImage, current: GreyImage, scale: f64) -> Self {
        let (gx, gy) = previous.gradients();
        let previous = previous.data.iter().zip(&gx.data).zip(&gy.data).map(|((&i, &x), &y)| [i, x, y]).collect();
        Self { previous, current, scale }
    }

    /// Calls `visit(r_p, J_p)` for every pixel p whose warp lands inside the previous
    /// frame, at `motion`.
    fn for_each_residual(&self, motion: &[f64; 3], mut visit: impl FnMut(f64, [f64; 3])) {
        let (w, h) = (self.current.width, self.current.height);
        let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
        let (sin, cos) = motion[2].sin_cos();
        let (xmax, ymax) = ((w - 1) as f64, (h - 1) as f64);
        for y in 0..h {
            let dy = y as f64 - cy;
            let row = &self.current.data[y * w..(y + 1) * w];
            for (x, &cur) in row.iter().enumerate() {
                let dx = x as f64 - cx;
                let wx = cx + cos * dx - sin * dy + self.scale * motion[0];
                let wy = cy + sin * dx + cos * dy + self.scale * motion[1];
                if !(wx >= 0.0 && wy >= 0.0 && wx <= xmax && wy <= ymax) {
                    continue;
                }
                let (x0, y0) = ((wx as usize).min(w - 2), (wy as usize).min(h - 2));
                let (fx, fy) = ((wx - x0 as f64) as f32, (wy - y0 as f64) as f32);
                let i = y0 * w + x0;
                let (a, b, c, d) =
                    (self.previous[i], self.previous[i + 1], self.previous[i + w], self.previous[i + w + 1]);
                let lerp =
                    |k: usize| (a[k] * (1.0 - fx) + b[k] * fx) * (1.0 - fy) + (c[k] * (1.0 - fx) + d[k] * fx) * fy;
                let r = (lerp(0) - cur) as f64;
                let (gx, gy) = (lerp(1) as f64, lerp(2) as f64);
                visit(r, [gx * self.scale, gy * self.scale, gx * (-sin * dx - cos * dy) + gy * (cos * dx - sin * dy)]);
            }
        }
    }

    /// JᵀWJ, JᵀWr, Σ w r² and the pixels used at `motion`, with w = `weight(r)` per pixel
    /// (1 for least squares).
    fn normal_equations(&self, motion: &[f64; 3], weight: impl Fn(f64) -> f64) -> Normal {
        let mut out = Normal { h: Matrix3::zeros(), b: Vector3::zeros(), cost: 0.0, n: 0 };
        // Accumulate in f64, from f32 samples.
        let mut hh = [0.0f64; 6];
        let mut bb = [0.0f64; 3];
        self.for_each_residual(motion, |r, j| {
            let w = weight(r);
            let wj = [w * j[0], w * j[1], w * j[2]];
            hh[0] += wj[0] * j[0];
            hh[1] += wj[0] * j[1];
            hh[2] += wj[0] * j[2];
            hh[3] += wj[1] * j[1];
            hh[4] += wj[1] * j[2];
            hh[5] += wj[2] * j[2];
            for k in 0..3 {
                bb[k] += wj[k] * r;
            }
            out.cost += w * r * r;
            out.n += 1;
        });
        out.h = Matrix3::new(hh[0], hh[1], hh[2], hh[1], hh[3], hh[4], hh[2], hh[4], hh[5]);
        out.b = Vector3::new(bb[0], bb[1], bb[2]);
        out
    }

    /// `step` within the trust region (on each step, not on the motion): at most
    /// MAX_STEP_PIXELS of this level's pixels, translation or rotation at the image's
    /// half-width; with how far the unlimited step would have moved a pixel.
    fn within_trust_region(&self, mut step: Vector3<f64>) -> (Vector3<f64>, f64) {
        let half_width = self.current.width as f64 / 2.0;
        let moved = ((step[0].powi(2) + step[1].powi(2)).sqrt() * self.scale).max(step[2].abs() * half_width);
        if moved > MAX_STEP_PIXELS {
            step *= MAX_STEP_PIXELS / moved;
        }
        (step, moved)
    }

    /// Iteratively reweighted least squares on this level from `motion`, with Tukey's
    /// biweight w(r) = (1 − (r/k)²)² for |r| < k, else 0, k = 4.685 ŝ and
    /// ŝ = 1.4826 · median |r| re-estimated at every iteration (95 % efficiency under
    /// Gaussian residuals); each Gauss–Newton step limited as Levenberg–Marquardt's.
    fn robust_motion(&self, motion: &[f64; 3]) -> [f64; 3] {
        let mut motion = *motion;
        for _ in 0..ROBUST_ITERATIONS {
            let mut abs = Vec::with_capacity(self.current.data.len());
            self.for_each_residual(&motion, |r, _| abs.push(r.abs()));
            if abs.len() < 4 {
                break;
            }
            let mid = abs.len() / 2;
            let k = 4.685 * 1.4826 * abs.select_nth_unstable_by(mid, f64::total_cmp).1.max(1e-12);
            let at = self.normal_equations(&motion, |r| (1.0 - (r / k).powi(2)).max(0.0).powi(2));
            let Some(step) = at.h.lu().solve(&-at.b) else { break };
            let (step, moved) = self.within_trust_region(step);
            motion = [motion[0] + step[0], motion[1] + step[1], motion[2] + step[2]];
            if moved < 1e-3 {
                break;
            }
        }
        motion
    }
}

/// Estimates the motion from `previous` to `current` (same size).
///
/// # Panics
/// If the frames differ in size.
pub fn align(previous: &GreyImage, current: &GreyImage, cfg: &AlignConfig) -> Alignment {
    assert_eq!((previous.width, previous.height), (current.width, current.height), "frames of one size");
    let mut pyramid = vec![(previous.clone(), current.clone())];
    while pyramid.len() < cfg.levels.max(1) {
        let (p, c) = pyramid.last().unwrap();
        if p.width < 16 || p.height < 16 {
            break;
        }
        let next = (p.half(), c.half());
        pyramid.push(next);
    }
    let mut motion = [0.0; 3];
    let mut iterations = 0;
    let pixels = |l: &Level| (l.current.width * l.current.height) as f64;
    let levels: Vec<Level> =
        pyramid.into_iter().enumerate().map(|(depth, (p, c))| Level::new(&p, c, 0.5f64.powi(depth as i32))).collect();
    let mut finest = None;
    for level in levels.iter().rev() {
        let min_n = (cfg.min_overlap * pixels(level)).max(4.0) as usize;
        let mut lambda = 1e-3;
        let mut at = level.normal_equations(&motion, |_| 1.0);
        for _ in 0..cfg.max_iterations {
            iterations += 1;
            let damped = at.h + Matrix3::from_diagonal(&at.h.diagonal()) * lambda;
            let Some(step) = damped.lu().solve(&-at.b) else { break };
            let (step, _) = level.within_trust_region(step);
            let candidate = [motion[0] + step[0], motion[1] + step[1], motion[2] + step[2]];
            let next = level.normal_equations(&candidate, |_| 1.0);
            let better = next.n >= min_n && next.cost / next.n as f64 <= at.cost / at.n.max(1) as f64;
            if better {
                motion = candidate;
                at = next;
                lambda = (lambda / 10.0).max(1e-7);
                // Converged once a step moves no pixel of this level by more than 1/100.
                let small = (step[0].powi(2) + step[1].powi(2)).sqrt() * level.scale < 1e-2
                    && step[2].abs() * 200.0 * level.scale < 1e-2;
                if small {
                    break;
                }
            } else {
                lambda *= 10.0;
                if lambda > 1e8 {
                    break;
                }
            }
        }
        finest = Some(at);
    }
    let (level, at) = (&levels[0], finest.expect("at least one level"));
    let robust_motion = levels.iter().rev().fold([0.0; 3], |m, l| l.robust_motion(&m));
    let dof = at.n.saturating_sub(3).max(1) as f64;
    let sigma2 = at.cost / dof;
    // A tiny ridge keeps (JᵀJ)⁻¹ finite on a blank frame, where it is huge anyway.
    let ridge = Matrix3::identity() * (1e-12 * at.h.trace()).max(1e-30);
    let covariance = (at.h + ridge).try_inverse().unwrap_or_else(|| Matrix3::identity() * 1e12) * sigma2;
    Alignment {
        motion,
        covariance,
        rms_residual: (at.cost / at.n.max(1) as f64).sqrt(),
        overlap: at.n as f64 / pixels(level),
        iterations,
        robust_motion,
    }
}
