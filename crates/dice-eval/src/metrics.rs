//! The metrics of DESIGN.md, for errors e_i and predicted covariances R_i:
//!
//! - LL: mean ln N(e_i; 0, R_i) = −½(p ln 2π + ln|R_i| + e_iᵀR_i⁻¹e_i), in nats;
//! - KLD: mean KL(N(0, R_i) ‖ N(0, R*_i)) (Eq. 5), where true covariances exist;
//! - NEES: mean e_iᵀR_i⁻¹e_i, p for a calibrated model;
//! - coverage: the fraction of samples with e_iᵀR_i⁻¹e_i below the χ²_p quantile
//!   at 0.68, 0.95 and 0.99 (equal to those levels for a calibrated model).

use dice_model::covariance::{kl_divergence, log_likelihood_and_mahalanobis};
use nalgebra::DMatrix;
use serde::Serialize;
use statrs::distribution::{ChiSquared, ContinuousCDF};

use crate::EvalError;

/// The coverage levels reported.
pub const COVERAGE_LEVELS: [f64; 3] = [0.68, 0.95, 0.99];

/// The scores of one method on one dataset.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Scores {
    /// Mean log-likelihood, nats.
    pub ll: f64,
    /// Mean KL divergence to the true covariance, where known.
    pub kld: Option<f64>,
    /// Mean normalised estimation error squared.
    pub nees: f64,
    /// Fraction inside the χ²_p quantile at each of [`COVERAGE_LEVELS`].
    pub coverage: [f64; 3],
    /// Number of samples.
    pub n: usize,
}

/// The χ²_p quantile at `level`.
pub fn chi2_quantile(p: usize, level: f64) -> f64 {
    ChiSquared::new(p as f64).expect("p > 0").inverse_cdf(level)
}

/// Scores covariances `covs` against `errors`, and against `true_covs` where given.
pub fn score(errors: &[Vec<f64>], covs: &[DMatrix<f64>], true_covs: Option<&[DMatrix<f64>]>) -> Result<Scores, EvalError> {
    let n = errors.len();
    if n == 0 || covs.len() != n {
        return Err(EvalError::Invalid(format!("{n} errors but {} covariances", covs.len())));
    }
    let p = errors[0].len();
    let thresholds = COVERAGE_LEVELS.map(|l| chi2_quantile(p, l));
    let not_pd = |i: usize| EvalError::Invalid(format!("covariance {i} is not positive definite"));
    let (mut ll, mut nees, mut inside) = (0.0, 0.0, [0usize; 3]);
    for (i, (e, r)) in errors.iter().zip(covs).enumerate() {
        let (l, m) = log_likelihood_and_mahalanobis(e, r).ok_or_else(|| not_pd(i))?;
        ll += l;
        nees += m;
        for (c, t) in inside.iter_mut().zip(thresholds) {
            *c += usize::from(m <= t);
        }
    }
    let kld = match true_covs {
        None => None,
        Some(t) => {
            let mut total = 0.0;
            for (i, (r, rt)) in covs.iter().zip(t).enumerate() {
                total += kl_divergence(r, rt).ok_or_else(|| not_pd(i))?;
            }
            Some(total / n as f64)
        }
    };
    Ok(Scores {
        ll: ll / n as f64,
        kld,
        nees: nees / n as f64,
        coverage: inside.map(|c| c as f64 / n as f64),
        n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};

    #[test]
    fn calibrated_gaussian_scores_as_theory_says() {
        // Errors drawn from N(0, R): NEES → p, coverage → levels, LL → −½(p ln 2π + ln|R| + p).
        let p = 3;
        let r = DMatrix::from_row_slice(3, 3, &[2.0, 0.3, 0.0, 0.3, 1.0, -0.2, 0.0, -0.2, 0.5]);
        let l = r.clone().cholesky().unwrap().l();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let n = 40_000;
        let errors: Vec<Vec<f64>> = (0..n)
            .map(|_| {
                let z = nalgebra::DVector::from_fn(p, |_, _| StandardNormal.sample(&mut rng));
                (&l * z).as_slice().to_vec()
            })
            .collect();
        let covs = vec![r.clone(); n];
        let s = score(&errors, &covs, Some(&covs)).unwrap();
        let want_ll = -0.5 * (p as f64 * (2.0 * std::f64::consts::PI).ln() + r.determinant().ln() + p as f64);
        assert!((s.ll - want_ll).abs() < 0.03, "{} vs {want_ll}", s.ll);
        assert!((s.nees - 3.0).abs() < 0.05, "{}", s.nees);
        for (c, l) in s.coverage.iter().zip(COVERAGE_LEVELS) {
            assert!((c - l).abs() < 0.01, "{c} vs {l}");
        }
        assert!(s.kld.unwrap().abs() < 1e-9);
    }

    #[test]
    fn chi2_quantiles_match_tables() {
        assert!((chi2_quantile(1, 0.95) - 3.841459).abs() < 1e-5);
        assert!((chi2_quantile(2, 0.99) - 9.210340).abs() < 1e-5);
        assert!((chi2_quantile(3, 0.68) - 3.505).abs() < 1e-2);
    }

    #[test]
    fn non_positive_definite_is_an_error() {
        let bad = DMatrix::from_row_slice(1, 1, &[-1.0]);
        assert!(score(&[vec![1.0]], &[bad], None).is_err());
    }
}
