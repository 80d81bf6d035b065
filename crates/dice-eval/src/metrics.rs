//! The metrics (docs/guide.md, "Metrics"), for errors e_i and predicted covariances R_i:
//!
//! - LL: mean ln N(e_i; 0, R_i) = −½(p ln 2π + ln|R_i| + e_iᵀR_i⁻¹e_i), in nats;
//! - KLD: mean KL(N(0, R_i) ‖ N(0, R*_i)) (Eq. 5), where true covariances exist;
//! - NEES: mean e_iᵀR_i⁻¹e_i, p for a calibrated model;
//! - coverage: the fraction of samples with e_iᵀR_i⁻¹e_i below the χ²_p quantile
//!   at 0.68, 0.95 and 0.99 (equal to those levels for a calibrated model);
//! - worst-decile LL: the mean of the lowest tenth of the per-sample LLs, where
//!   over-confidence shows;
//! - Spearman: the rank correlation of ln|R_i| with e_iᵀM⁻¹e_i, M = (1/n) Σ e eᵀ the
//!   errors' second moment, both free of units (Fig. 6: do larger
//!   predicted covariances go with larger errors?), undefined for a constant.

use std::collections::BTreeMap;

use dice_core::covariance::{kl_divergence, log_det, log_likelihood_and_mahalanobis};
use nalgebra::DMatrix;
use serde::Serialize;
use statrs::distribution::{ChiSquared, ContinuousCDF};

use crate::EvalError;
use crate::baseline::Labelled;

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
    /// Mean LL of the worst tenth of the samples (at least one).
    pub ll_worst_decile: f64,
    /// Spearman's rank correlation of ln|R_i| with e_iᵀM⁻¹e_i (M the errors' second
    /// moment): unit-free; `None` where either is constant.
    pub spearman: Option<f64>,
    /// Number of samples.
    pub n: usize,
}

/// The χ²_p quantile at `level`.
pub fn chi2_quantile(p: usize, level: f64) -> f64 {
    ChiSquared::new(p as f64).expect("p > 0").inverse_cdf(level)
}

/// Scores covariances `covs` against `errors`, and against `true_covs` where given.
pub fn score(
    errors: &[Vec<f64>],
    covs: &[DMatrix<f64>],
    true_covs: Option<&[DMatrix<f64>]>,
) -> Result<Scores, EvalError> {
    let n = errors.len();
    if n == 0 || covs.len() != n {
        return Err(EvalError::Invalid(format!("{n} errors but {} covariances", covs.len())));
    }
    let p = errors[0].len();
    let thresholds = COVERAGE_LEVELS.map(|l| chi2_quantile(p, l));
    let not_pd = |i: usize| EvalError::Invalid(format!("covariance {i} is not positive definite"));
    let (mut lls, mut nees, mut inside) = (Vec::with_capacity(n), 0.0, [0usize; 3]);
    for (i, (e, r)) in errors.iter().zip(covs).enumerate() {
        let (l, m) = log_likelihood_and_mahalanobis(e, r).ok_or_else(|| not_pd(i))?;
        lls.push(l);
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
    let ll = lls.iter().sum::<f64>() / n as f64;
    lls.sort_by(f64::total_cmp);
    let worst = n.div_ceil(10);
    // Every R was factorised above, so no NaN is left here.
    let log_dets: Vec<f64> = covs.iter().map(|r| log_det(r).unwrap_or(f64::NAN)).collect();
    let sizes = whitened_sizes(errors);
    Ok(Scores {
        ll,
        kld,
        nees: nees / n as f64,
        coverage: inside.map(|c| c as f64 / n as f64),
        ll_worst_decile: lls[..worst].iter().sum::<f64>() / worst as f64,
        spearman: sizes.and_then(|m| spearman(&log_dets, &m)),
        n,
    })
}

/// e_iᵀ M⁻¹ e_i with M = (1/n) Σ e eᵀ, the second moment of the errors scored: the
/// size of each error free of units (the same for any rescaling of a component).
/// `None` when M is singular (a component that is always zero).
fn whitened_sizes(errors: &[Vec<f64>]) -> Option<Vec<f64>> {
    let p = errors.first()?.len();
    let mut m = DMatrix::zeros(p, p);
    for e in errors {
        let v = nalgebra::DVector::from_row_slice(e);
        m += &v * v.transpose();
    }
    let ch = (m / errors.len() as f64).cholesky()?;
    Some(
        errors
            .iter()
            .map(|e| {
                let v = nalgebra::DVector::from_row_slice(e);
                v.dot(&ch.solve(&v))
            })
            .collect(),
    )
}

/// Ranks 1..n of `v`, ties given their mean rank.
fn ranks(v: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..v.len()).collect();
    order.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
    let mut out = vec![0.0; v.len()];
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j + 1 < order.len() && v[order[j + 1]] == v[order[i]] {
            j += 1;
        }
        for &k in &order[i..=j] {
            out[k] = (i + j) as f64 / 2.0 + 1.0;
        }
        i = j + 1;
    }
    out
}

/// Spearman's rank correlation: Pearson's correlation of the ranks (ties
/// averaged); `None` if either variable is constant or there are fewer than two values.
pub fn spearman(a: &[f64], b: &[f64]) -> Option<f64> {
    if a.len() != b.len() || a.len() < 2 {
        return None;
    }
    let (ra, rb) = (ranks(a), ranks(b));
    let mean = (a.len() as f64 + 1.0) / 2.0;
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in ra.iter().zip(&rb) {
        sab += (x - mean) * (y - mean);
        saa += (x - mean).powi(2);
        sbb += (y - mean).powi(2);
    }
    (saa > 0.0 && sbb > 0.0).then(|| sab / (saa * sbb).sqrt())
}

/// One method's scores on a data set, as `dice eval` reports them.
#[derive(Clone, Debug, Serialize)]
pub struct MethodScores {
    /// The method's label.
    pub method: String,
    /// Its scores on every sample.
    #[serde(flatten)]
    pub scores: Scores,
    /// With a fitted scale c: c, and the LL under c·R.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub scale: Option<f64>,
    /// The LL under c·R.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ll_scaled: Option<f64>,
    /// The scores of each class of samples.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub classes: BTreeMap<String, Scores>,
    /// The joint log-likelihood of the errors in their runs, per sample
    /// ([`crate::sequence`]): the LL for a per-frame method, its own for a sequence model.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sequence_ll: Option<f64>,
}

/// The scores of each method's covariances `(label, R_i)` for `errors` (and
/// `truth`, where known): on every sample, under the scale factor `scales[label]`
/// where one is given, and on each class of samples (class name → indices).
pub fn score_methods(
    errors: &[Vec<f64>],
    truth: Option<&[DMatrix<f64>]>,
    methods: &[Labelled],
    scales: Option<&BTreeMap<String, f64>>,
    classes: &BTreeMap<String, Vec<usize>>,
) -> Result<Vec<MethodScores>, EvalError> {
    let context = |what: String| move |e: EvalError| EvalError::Invalid(format!("scoring {what}: {e}"));
    let mut rows = Vec::with_capacity(methods.len());
    for (method, covs) in methods {
        let scores = score(errors, covs, truth).map_err(context(method.clone()))?;
        let scale = scales.and_then(|s| s.get(method).copied());
        let ll_scaled = match scale {
            Some(c) => Some(score(errors, &covs.iter().map(|r| r * c).collect::<Vec<_>>(), None)?.ll),
            None => None,
        };
        let mut by_class = BTreeMap::new();
        for (class, idx) in classes {
            let t = truth.map(|t| pick(t, idx));
            let s = score(&pick(errors, idx), &pick(covs, idx), t.as_deref())
                .map_err(context(format!("{method} on class {class}")))?;
            by_class.insert(class.clone(), s);
        }
        rows.push(MethodScores {
            method: method.clone(),
            scores,
            scale,
            ll_scaled,
            classes: by_class,
            sequence_ll: None,
        });
    }
    Ok(rows)
}

/// The elements of `v` at `idx`.
fn pick<T: Clone>(v: &[T], idx: &[usize]) -> Vec<T> {
    idx.iter().map(|&i| v[i].clone()).collect()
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
    fn the_rank_correlation_is_free_of_units_and_matches_dense_formulas() {
        // Covariances whose size and shape vary, errors drawn from them.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let n = 300;
        let (mut errors, mut covs) = (Vec::new(), Vec::new());
        for i in 0..n {
            let a = 1.0 + (i % 17) as f64;
            // Size a, and a shape that turns with i.
            let c = 0.8 * ((i % 5) as f64 / 4.0 - 0.5);
            let r = DMatrix::from_row_slice(2, 2, &[a * 1e-6, a * c * 2e-5, a * c * 2e-5, a * 4e-4]);
            let l = r.clone().cholesky().unwrap().l();
            let z = nalgebra::DVector::from_fn(2, |_, _| StandardNormal.sample(&mut rng));
            errors.push((&l * z).as_slice().to_vec());
            covs.push(r);
        }
        let rho = score(&errors, &covs, None).unwrap().spearman.unwrap();
        // Independently: dense determinants and the dense inverse of the second moment.
        let m = errors.iter().fold(DMatrix::zeros(2, 2), |m, e| {
            let v = nalgebra::DVector::from_row_slice(e);
            m + &v * v.transpose()
        }) / n as f64;
        let m_inv = m.try_inverse().unwrap();
        let sizes: Vec<f64> = errors
            .iter()
            .map(|e| {
                let v = nalgebra::DVector::from_row_slice(e);
                (v.transpose() * &m_inv * &v)[(0, 0)]
            })
            .collect();
        let dets: Vec<f64> = covs.iter().map(|r| r.determinant().ln()).collect();
        assert!((rho - spearman(&dets, &sizes).unwrap()).abs() < 1e-12);
        // Millimetres instead of metres in the first component: the same statistic.
        let k = 1000.0;
        let s = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![k, 1.0]));
        let errors_mm: Vec<Vec<f64>> = errors.iter().map(|e| vec![e[0] * k, e[1]]).collect();
        let covs_mm: Vec<DMatrix<f64>> = covs.iter().map(|r| &s * r * &s).collect();
        let rho_mm = score(&errors_mm, &covs_mm, None).unwrap().spearman.unwrap();
        assert!((rho - rho_mm).abs() < 1e-9, "{rho} vs {rho_mm}");
        assert!(rho > 0.2, "larger covariances go with larger errors here: {rho}");
    }

    #[test]
    fn spearman_matches_hand_computed_and_closed_form_values() {
        // Ties: ranks of b are [1, 2, 3.5, 5, 3.5]; Pearson of the ranks is 8/√95.
        let r = spearman(&[1.0, 2.0, 3.0, 4.0, 5.0], &[5.0, 6.0, 7.0, 8.0, 7.0]).unwrap();
        assert!((r - 8.0 / 95f64.sqrt()).abs() < 1e-12, "{r}");
        // Without ties: 1 − 6Σd²/(n(n²−1)).
        let a = [0.3, -1.2, 4.0, 2.2, 0.9, -0.4, 3.1];
        let b = [1.0, 0.2, 0.1, 5.0, 2.0, -3.0, 4.0];
        let (ra, rb) = (ranks(&a), ranks(&b));
        let d2: f64 = ra.iter().zip(&rb).map(|(x, y)| (x - y).powi(2)).sum();
        let n = a.len() as f64;
        assert!((spearman(&a, &b).unwrap() - (1.0 - 6.0 * d2 / (n * (n * n - 1.0)))).abs() < 1e-12);
        // Invariant under monotone maps; −1 reversed; undefined for a constant.
        assert!((spearman(&a, &a.map(f64::exp)).unwrap() - 1.0).abs() < 1e-12);
        assert!((spearman(&a, &a.map(|v| -v)).unwrap() + 1.0).abs() < 1e-12);
        assert!(spearman(&a, &[2.0; 7]).is_none());
    }

    #[test]
    fn worst_decile_is_the_lowest_tenth() {
        // Unit variance, errors 0..19: the worst 2 are e = 19 and 18.
        let errors: Vec<Vec<f64>> = (0..20).map(|i| vec![i as f64]).collect();
        let covs = vec![DMatrix::from_element(1, 1, 1.0); 20];
        let s = score(&errors, &covs, None).unwrap();
        let ll = |e: f64| -0.5 * ((2.0 * std::f64::consts::PI).ln() + e * e);
        assert!((s.ll_worst_decile - 0.5 * (ll(19.0) + ll(18.0))).abs() < 1e-9);
        assert!(s.spearman.is_none(), "a constant covariance has no rank correlation");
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
