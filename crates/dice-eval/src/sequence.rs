//! Errors that come in runs (issue 47): the first-order autoregressive model of a
//! sequence's errors, e_i = A_i e_{i−1} + w_i with w_i ~ N(0, Q_i), and its exact
//! log-likelihood. Eq. 13 and Eq. 17 take the errors as independent; within an
//! occlusion or a stretch of blur they are not, and a run of small correlated errors
//! is then trusted as if it averaged out.
//!
//! The joint density of a run of errors factors into conditionals,
//! p(e_0, …, e_n) = p(e_0) Π_i p(e_i | e_{i−1}), each Gaussian:
//! log p(e_i | e_{i−1}) = log N(e_i − A_i e_{i−1}; 0, Q_i). The first error of a run
//! (a sample whose motion does not start where the one before ended) takes its own
//! covariance P_i. With A_i = 0 and Q_i = P_i = R_i this is the sum of per-frame
//! log-likelihoods, today's model exactly.
//!
//! [`ConstantAr1`] is the no-network baseline of the model: one A and one Q fitted to
//! a training set's consecutive errors by least squares, A kept stable (spectral
//! radius below 1), and the stationary covariance P = A P Aᵀ + Q for a run's first error.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// The file a run keeps its [`ConstantAr1`] in.
pub const CONSTANT_AR1_FILE: &str = "constant-ar1.json";

/// log N(x; 0, S) for a positive definite S, by its Cholesky factor.
pub fn gaussian_log_density(x: &DVector<f64>, s: &DMatrix<f64>) -> Option<f64> {
    let chol = s.clone().cholesky()?;
    let log_det = 2.0 * chol.l().diagonal().iter().map(|d| d.ln()).sum::<f64>();
    let quad = x.dot(&chol.solve(x));
    Some(-0.5 * (x.len() as f64 * (2.0 * std::f64::consts::PI).ln() + log_det + quad))
}

/// Each sample's log-likelihood under the autoregressive model: sample i with a
/// predecessor j (`predecessors[i]`) scores log N(e_i − A_i e_j; 0, Q_i), one without
/// scores log N(e_i; 0, P_i); `model(i)` gives (A_i, Q_i, P_i). Their sum is the joint
/// log-likelihood of the errors. `None` where a covariance is not positive definite.
pub fn sequence_log_likelihoods(
    errors: &[DVector<f64>],
    predecessors: &[Option<usize>],
    mut model: impl FnMut(usize) -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>),
) -> Option<Vec<f64>> {
    (0..errors.len())
        .map(|i| {
            let (a, q, p) = model(i);
            match predecessors[i] {
                Some(j) => gaussian_log_density(&(&errors[i] - a * &errors[j]), &q),
                None => gaussian_log_density(&errors[i], &p),
            }
        })
        .collect()
}

/// A carry-over network's terms (A_i, Q_i) per sample as every consumer takes them:
/// where sample i continues a run (`predecessors[i]`) they stay; where a run starts,
/// the error has no predecessor to carry over from, so A_i becomes 0 and Q_i the
/// stationary covariance of (A_i, Q_i) ([`stationary_covariance`]), as
/// [`ConstantAr1`] takes a run's first error under its P.
pub fn run_terms(carry_over: &mut [DMatrix<f64>], covariances: &mut [DMatrix<f64>], predecessors: &[Option<usize>]) {
    for ((a, q), pred) in carry_over.iter_mut().zip(covariances.iter_mut()).zip(predecessors) {
        if pred.is_none() {
            *q = stationary_covariance(a, q);
            a.fill(0.0);
        }
    }
}

/// Each error's marginal covariance under the autoregressive model with carry-overs
/// `carry_over` (A_i) and innovation covariances `innovation` (Q_i):
/// P_i = A_i P_j A_iᵀ + Q_i for sample i's predecessor j, P_i = Q_i where a run
/// starts (after [`run_terms`], the stationary covariance there). What a consumer that
/// takes the errors as independent should use of such a model.
pub fn marginal_covariances(
    carry_over: &[DMatrix<f64>],
    innovation: &[DMatrix<f64>],
    predecessors: &[Option<usize>],
) -> Vec<DMatrix<f64>> {
    let mut out: Vec<DMatrix<f64>> = Vec::with_capacity(innovation.len());
    for (i, q) in innovation.iter().enumerate() {
        let p = match predecessors[i] {
            Some(j) => &carry_over[i] * &out[j] * carry_over[i].transpose() + q,
            None => q.clone(),
        };
        out.push((&p + p.transpose()) * 0.5);
    }
    out
}

/// The constant covariance's counterpart in the autoregressive model: one carry-over
/// A and one innovation covariance Q for every frame (stored as `constant-ar1.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConstantAr1 {
    /// Dimension of the errors.
    pub p: usize,
    /// Pairs of consecutive errors it was fitted on.
    pub pairs: usize,
    /// A, row-major.
    pub a: Vec<f64>,
    /// Q, row-major.
    pub q: Vec<f64>,
    /// The stationary covariance P = A P Aᵀ + Q, row-major: a run's first error's.
    pub stationary: Vec<f64>,
}

/// Largest spectral radius a fitted A keeps: an A past it is scaled back to it.
pub const MAX_SPECTRAL_RADIUS: f64 = 0.99;

impl ConstantAr1 {
    /// Least squares on the pairs (e_j, e_i) of consecutive errors (`predecessors[i] =
    /// Some(j)`): A = S₁₀ S₀₀⁻¹ with S₁₀ = Σ e_i e_jᵀ and S₀₀ = Σ e_j e_jᵀ (the
    /// Gaussian maximum likelihood of the conditionals), scaled to a spectral radius of
    /// at most [`MAX_SPECTRAL_RADIUS`]; Q the mean of the residuals' outer products;
    /// P the solution of P = A P Aᵀ + Q.
    pub fn fit(errors: &[DVector<f64>], predecessors: &[Option<usize>]) -> Result<Self, String> {
        let p = errors.first().map_or(0, |e| e.len());
        let pairs = consecutive_pairs(predecessors);
        if pairs.len() <= p {
            return Err(format!(
                "{} pairs of consecutive errors: fitting a {p}x{p} carry-over needs more than {p}",
                pairs.len()
            ));
        }
        let (mut s10, mut s00) = (DMatrix::zeros(p, p), DMatrix::zeros(p, p));
        for &(i, j) in &pairs {
            s10 += &errors[i] * errors[j].transpose();
            s00 += &errors[j] * errors[j].transpose();
        }
        let inv = s00.try_inverse().ok_or("the earlier errors of the pairs span fewer than p directions")?;
        let mut a = s10 * inv;
        let radius = a.complex_eigenvalues().iter().map(|l| l.norm()).fold(0.0, f64::max);
        if radius > MAX_SPECTRAL_RADIUS {
            a *= MAX_SPECTRAL_RADIUS / radius;
        }
        Self::for_pairs(errors, &pairs, a)
    }

    /// The model with the carry-over `a` given, Q the mean of the residuals' outer
    /// products for it and P its stationary covariance (a network's start, whose A is
    /// bounded more tightly than [`Self::fit`]'s).
    pub fn with_carry_over(
        errors: &[DVector<f64>],
        predecessors: &[Option<usize>],
        a: DMatrix<f64>,
    ) -> Result<Self, String> {
        Self::for_pairs(errors, &consecutive_pairs(predecessors), a)
    }

    /// The model with carry-over `a` on the pairs (i, j) of consecutive errors.
    fn for_pairs(errors: &[DVector<f64>], pairs: &[(usize, usize)], a: DMatrix<f64>) -> Result<Self, String> {
        let p = a.nrows();
        let mut q = DMatrix::zeros(p, p);
        for &(i, j) in pairs {
            let w = &errors[i] - &a * &errors[j];
            q += &w * w.transpose();
        }
        q /= pairs.len().max(1) as f64;
        if q.clone().cholesky().is_none() {
            return Err("the residuals' covariance Q is not positive definite".into());
        }
        let stationary = row_major(&stationary_covariance(&a, &q));
        Ok(Self { p, pairs: pairs.len(), a: row_major(&a), q: row_major(&q), stationary })
    }

    /// A as a matrix.
    pub fn a(&self) -> DMatrix<f64> {
        DMatrix::from_row_slice(self.p, self.p, &self.a)
    }

    /// Q as a matrix.
    pub fn q(&self) -> DMatrix<f64> {
        DMatrix::from_row_slice(self.p, self.p, &self.q)
    }

    /// P as a matrix.
    pub fn stationary(&self) -> DMatrix<f64> {
        DMatrix::from_row_slice(self.p, self.p, &self.stationary)
    }
}

/// The pairs (i, j) of samples i with a predecessor j.
fn consecutive_pairs(predecessors: &[Option<usize>]) -> Vec<(usize, usize)> {
    predecessors.iter().enumerate().filter_map(|(i, j)| j.map(|j| (i, j))).collect()
}

/// P = Σ_k A^k Q (Aᵀ)^k, the solution of P = A P Aᵀ + Q for a stable A, summed by
/// doubling (P ← P + M P Mᵀ, M ← M²) until M vanishes: the marginal covariance of an
/// error whose run began long before, under a carry-over A and innovation covariance Q.
pub fn stationary_covariance(a: &DMatrix<f64>, q: &DMatrix<f64>) -> DMatrix<f64> {
    let (mut p, mut m) = (q.clone(), a.clone());
    for _ in 0..64 {
        p = &p + &m * &p * m.transpose();
        m = &m * &m;
        if m.norm() < 1e-18 {
            break;
        }
    }
    (&p + p.transpose()) * 0.5
}

/// A matrix's entries row by row.
fn row_major(m: &DMatrix<f64>) -> Vec<f64> {
    m.transpose().as_slice().to_vec()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pseudo_random(n: usize, seed: u64) -> Vec<f64> {
        let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        (0..n)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                (s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
            })
            .collect()
    }

    fn spd(p: usize, seed: u64) -> DMatrix<f64> {
        let m = DMatrix::from_vec(p, p, pseudo_random(p * p, seed));
        &m * m.transpose() + DMatrix::identity(p, p) * 0.3
    }

    #[test]
    fn the_sequence_likelihood_is_the_dense_density_of_the_stacked_errors() {
        // One run of n errors: e = M w with M = (I − 𝒜)⁻¹, 𝒜 holding A_i below the block
        // diagonal, w ~ N(0, blockdiag(P_0, Q_1, …)); so stacked e ~ N(0, M D Mᵀ).
        let (p, n) = (3, 6);
        let a: Vec<DMatrix<f64>> =
            (0..n).map(|i| DMatrix::from_vec(p, p, pseudo_random(p * p, 10 + i as u64)) * 0.4).collect();
        let q: Vec<DMatrix<f64>> = (0..n).map(|i| spd(p, 30 + i as u64)).collect();
        let p0 = spd(p, 99);
        let errors: Vec<DVector<f64>> = (0..n).map(|i| DVector::from_vec(pseudo_random(p, 50 + i as u64))).collect();
        let preds: Vec<Option<usize>> = (0..n).map(|i: usize| i.checked_sub(1)).collect();
        let got: f64 = sequence_log_likelihoods(&errors, &preds, |i| (a[i].clone(), q[i].clone(), p0.clone()))
            .unwrap()
            .iter()
            .sum();
        let mut big_a = DMatrix::zeros(n * p, n * p);
        let mut d = DMatrix::zeros(n * p, n * p);
        for i in 0..n {
            if i > 0 {
                big_a.view_mut((i * p, (i - 1) * p), (p, p)).copy_from(&a[i]);
            }
            d.view_mut((i * p, i * p), (p, p)).copy_from(if i == 0 { &p0 } else { &q[i] });
        }
        let m = (DMatrix::identity(n * p, n * p) - big_a).try_inverse().unwrap();
        let sigma = &m * d * m.transpose();
        // Its diagonal blocks are the marginal covariances (the first error's is P_0).
        let first_q: Vec<DMatrix<f64>> = (0..n).map(|i| if i == 0 { p0.clone() } else { q[i].clone() }).collect();
        for (i, marginal) in marginal_covariances(&a, &first_q, &preds).iter().enumerate() {
            let block = sigma.view((i * p, i * p), (p, p));
            assert!((marginal - block).abs().max() < 1e-9 * block.abs().max(), "block {i}");
        }
        let stacked = DVector::from_iterator(n * p, errors.iter().flat_map(|e| e.iter().copied()));
        let inv = sigma.clone().try_inverse().unwrap();
        let dense = -0.5
            * ((n * p) as f64 * (2.0 * std::f64::consts::PI).ln()
                + sigma.determinant().ln()
                + (stacked.transpose() * inv * &stacked)[(0, 0)]);
        assert!((got - dense).abs() < 1e-9 * dense.abs().max(1.0), "{got} vs dense {dense}");
        // A = 0 and Q = P = R: the sum of the per-frame log-likelihoods, each dense.
        let r = spd(p, 7);
        let (r_inv, r_det) = (r.clone().try_inverse().unwrap(), r.determinant());
        let per_frame: f64 = errors
            .iter()
            .map(|e| {
                -0.5 * (p as f64 * (2.0 * std::f64::consts::PI).ln()
                    + r_det.ln()
                    + (e.transpose() * &r_inv * e)[(0, 0)])
            })
            .sum();
        let zero = sequence_log_likelihoods(&errors, &preds, |_| (DMatrix::zeros(p, p), r.clone(), r.clone())).unwrap();
        assert!((zero.iter().sum::<f64>() - per_frame).abs() < 1e-12);
    }

    #[test]
    fn a_run_starts_at_the_marginal_a_long_run_reaches() {
        // Under one (A, Q), the marginal of an error k steps into a run that began at 0 tends to
        // the stationary covariance; run_terms puts exactly that at a run's start, with A = 0.
        let (p, n) = (3, 400);
        let a = DMatrix::from_vec(p, p, pseudo_random(p * p, 3)) * 0.3;
        let q = spd(p, 4);
        let preds: Vec<Option<usize>> = (0..n).map(|i: usize| i.checked_sub(1)).collect();
        let long = marginal_covariances(&vec![a.clone(); n], &vec![q.clone(); n], &preds);
        let stationary = stationary_covariance(&a, &q);
        assert!((&long[n - 1] - &stationary).abs().max() < 1e-9 * stationary.abs().max());
        assert!((&long[0] - &stationary).abs().max() > 1e-3, "the first of a fresh run is only Q");
        let (mut terms_a, mut terms_q) = (vec![a.clone(); 3], vec![q.clone(); 3]);
        run_terms(&mut terms_a, &mut terms_q, &[None, Some(0), None]);
        assert_eq!((terms_a[0].clone(), terms_q[0].clone()), (DMatrix::zeros(p, p), stationary.clone()));
        assert_eq!((terms_a[1].clone(), terms_q[1].clone()), (a, q));
        assert_eq!(terms_q[2], stationary);
    }

    #[test]
    fn the_constant_fit_recovers_a_simulated_carry_over_and_stays_stable() {
        // e_i = A e_{i−1} + w_i in two runs of 4000; w from a fixed pseudo-random stream
        // (uniform, variance 1/3 a component), so Q = I/3.
        let p = 2;
        let a_true = DMatrix::from_row_slice(2, 2, &[0.8, 0.1, -0.2, 0.5]);
        let noise = pseudo_random(2 * 8000, 5);
        let (mut errors, mut preds) = (Vec::new(), Vec::new());
        for run in 0..2 {
            let mut e = DVector::zeros(p);
            for k in 0..4000 {
                let i = run * 4000 + k;
                e = &a_true * e + DVector::from_row_slice(&noise[2 * i..2 * i + 2]);
                preds.push((k > 0).then(|| errors.len() - 1));
                errors.push(e.clone());
            }
        }
        let fit = ConstantAr1::fit(&errors, &preds).unwrap();
        assert_eq!(fit.pairs, 7998);
        assert!((fit.a() - &a_true).abs().max() < 0.03, "A = {}", fit.a());
        assert!((fit.q() - DMatrix::identity(p, p) / 3.0).abs().max() < 0.02, "Q = {}", fit.q());
        let (a, q, s) = (fit.a(), fit.q(), fit.stationary());
        assert!((&a * &s * a.transpose() + &q - &s).abs().max() < 1e-12, "P = A P Aᵀ + Q");
        // A random walk's fit is scaled back inside the unit circle.
        let walk: Vec<DVector<f64>> =
            (0..200).map(|i| DVector::from_vec(vec![i as f64, (i * i) as f64 * 0.01])).collect();
        let preds: Vec<Option<usize>> = (0..200).map(|i: usize| i.checked_sub(1)).collect();
        let fit = ConstantAr1::fit(&walk, &preds).unwrap();
        let radius = fit.a().complex_eigenvalues().iter().map(|l| l.norm()).fold(0.0, f64::max);
        assert!((radius - MAX_SPECTRAL_RADIUS).abs() < 1e-9, "{radius}");
    }
}
