//! The methods a model is compared with.
//!
//! - `constant`: the one covariance C = (1/N) Σ e eᵀ of the training errors
//!   (zero mean, as the sensor is assumed unbiased; Sec. V-E), fitted at training
//!   time and kept in the run directory;
//! - `cello`: CELLO's kernel estimate over the training errors ([`crate::cello`]),
//!   fitted at training time and kept in the run directory;
//! - `oracle`: the labels' true covariance (simulation only), the upper bound;
//! - `cramer-rao`: the sensor's own Cramér–Rao bound (the data set's
//!   `cramer-rao.csv`) times the one factor fitted on the training split (the
//!   paper's "empirically determined factor": the bound is a lower bound), kept
//!   in the run directory as `cramer-rao.json`;
//! - `dice+cramer-rao`: that scaled bound as one more member of dice's ensemble,
//!   with the weight of the whole ensemble: ½(R + c·B), the moment-matched mixture
//!   of the two Gaussians (an ensemble's covariance is its members' mean). It is
//!   ⪰ ½R and ⪰ ½c·B, so it is never more than twice as confident as either;
//! - `cramer-rao+shift` and `dice+cramer-rao+shift`: `cramer-rao` and
//!   `dice+cramer-rao` plus δδᵀ, δ = z − z_robust the odometry's robust shift (the
//!   data set's `robust-shift.csv`): how far the pixels a robust re-estimate rejects
//!   pulled the measurement. With e = δ + (e − δ) and the second part independent of
//!   δ, E[eeᵀ | δ] = δδᵀ + Cov(e − δ): the shift's outer product at weight 1, nothing
//!   fitted, on top of a covariance of the rest. For a run whose networks were trained
//!   on e − δ (`target: error_less_shift`) that covariance of the rest is theirs:
//!   `dice+cramer-rao+shift` is ½(R + c_rest·B) + δδᵀ, c_rest the bound's factor
//!   fitted on e − δ, and `dice` itself is R + δδᵀ;
//! - `file:PATH`: a covariance CSV, matched to the samples by frame path.

use std::path::PathBuf;

use dice_core::covariance::{from_upper_triangle, upper_triangle};
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use crate::EvalError;

/// A method's label and its covariance R_i of every sample, in order.
pub type Labelled = (String, Vec<DMatrix<f64>>);

/// A baseline named on the command line.
#[derive(Clone, Debug, PartialEq)]
pub enum Method {
    /// The training set's constant covariance.
    Constant,
    /// The constant carry-over model of errors in runs ([`crate::sequence::ConstantAr1`]):
    /// per frame its stationary covariance P, in a run e_i = A e_{i−1} + w_i, w_i ~ N(0, Q).
    ConstantAr1,
    /// CELLO, fitted on the training split.
    Cello,
    /// The true covariance of the labels.
    Oracle,
    /// The data set's own Cramér–Rao covariances times the run's fitted factor.
    CramerRao,
    /// dice's covariance and the scaled bound as two equal members of one mixture.
    DiceCramerRao,
    /// The scaled bound plus the outer product of the robust shift, c·B + δδᵀ.
    CramerRaoShift,
    /// The mixture plus the outer product of the robust shift, ½(R + c·B) + δδᵀ.
    DiceCramerRaoShift,
    /// Covariances read from a CSV file.
    File(PathBuf),
}

impl Method {
    /// Parses `constant`, `constant+ar1`, `cello`, `oracle`, `cramer-rao`, `dice+cramer-rao`,
    /// `cramer-rao+shift`, `dice+cramer-rao+shift` or `file:PATH`.
    pub fn parse(text: &str) -> Result<Self, String> {
        match text.trim() {
            "constant" => Ok(Method::Constant),
            "constant+ar1" => Ok(Method::ConstantAr1),
            "oracle" => Ok(Method::Oracle),
            "cello" => Ok(Method::Cello),
            "cramer-rao" => Ok(Method::CramerRao),
            "dice+cramer-rao" => Ok(Method::DiceCramerRao),
            "cramer-rao+shift" => Ok(Method::CramerRaoShift),
            "dice+cramer-rao+shift" => Ok(Method::DiceCramerRaoShift),
            t => match t.strip_prefix("file:") {
                Some(p) if !p.is_empty() => Ok(Method::File(PathBuf::from(p))),
                _ => Err(format!(
                    "unknown baseline `{t}`: expected constant, constant+ar1, cello, oracle, cramer-rao, \
                     dice+cramer-rao, cramer-rao+shift, dice+cramer-rao+shift or file:PATH"
                )),
            },
        }
    }

    /// The name shown in tables.
    pub fn label(&self) -> String {
        match self {
            Method::Constant => "constant".into(),
            Method::ConstantAr1 => "constant+ar1".into(),
            Method::Cello => "cello".into(),
            Method::Oracle => "oracle".into(),
            Method::CramerRao => "cramer-rao".into(),
            Method::DiceCramerRao => "dice+cramer-rao".into(),
            Method::CramerRaoShift => "cramer-rao+shift".into(),
            Method::DiceCramerRaoShift => "dice+cramer-rao+shift".into(),
            Method::File(p) => format!("file:{}", p.display()),
        }
    }

    /// Whether the method reads the data set's robust shifts δ (the `+shift` methods).
    pub fn uses_shifts(&self) -> bool {
        matches!(self, Method::CramerRaoShift | Method::DiceCramerRaoShift)
    }
}

/// The constant covariance of the training errors, as stored in `constant.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConstantBaseline {
    /// Dimension of the errors.
    pub p: usize,
    /// Number of training errors it was fitted on.
    pub n: usize,
    /// Upper triangle of C, row-major (`cov_i_j` order).
    pub cov: Vec<f64>,
}

impl ConstantBaseline {
    /// C = (1/N) Σ e eᵀ over `errors` (each of length p).
    pub fn fit(errors: &[Vec<f64>]) -> Result<Self, EvalError> {
        let p = errors.first().map(Vec::len).ok_or_else(|| EvalError::Invalid("no training errors".into()))?;
        let mut c = DMatrix::<f64>::zeros(p, p);
        for e in errors {
            let v = nalgebra::DVector::from_row_slice(e);
            c += &v * v.transpose();
        }
        c /= errors.len() as f64;
        if c.iter().any(|v| !v.is_finite()) {
            return Err(EvalError::Invalid(
                "the training errors' second moment overflows f64 (errors of 1e154 or more): rescale them".into(),
            ));
        }
        if c.clone().cholesky().is_none() {
            return Err(EvalError::Invalid(
                "the training errors' covariance is singular (a component is always zero, or two are proportional)"
                    .into(),
            ));
        }
        Ok(Self { p, n: errors.len(), cov: upper_triangle(&c) })
    }

    /// The matrix C.
    pub fn matrix(&self) -> DMatrix<f64> {
        from_upper_triangle(&self.cov, self.p)
    }
}

/// The factor applied to a sensor's Cramér–Rao covariances, as stored in
/// `cramer-rao.json`: c = [`fit_scale`] of the training split's errors under
/// their bounds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CramerRaoScale {
    /// The factor c.
    pub scale: f64,
    /// The training samples it was fitted on.
    pub n: usize,
}

/// The scalar c that maximises the mean log-likelihood of `errors` under the
/// covariances c·R_i: d/dc Σ −½(p ln c + m_i / c) = 0 gives c = (1/Np) Σ m_i,
/// m_i = e_iᵀR_i⁻¹e_i (the NEES over p). Fitted on held-out training data, it
/// separates a method's learned shape from its learned scale (`eval --fit-scale`).
pub fn fit_scale(errors: &[Vec<f64>], covs: &[DMatrix<f64>]) -> Result<f64, EvalError> {
    let p = errors.first().map_or(1, Vec::len) as f64;
    let nees = crate::metrics::score(errors, covs, None)?.nees;
    Ok(nees / p)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_is_the_zero_mean_second_moment() {
        let errors = vec![vec![1.0, 2.0], vec![-1.0, 0.0], vec![3.0, -2.0]];
        let c = ConstantBaseline::fit(&errors).unwrap().matrix();
        // Σ e eᵀ / 3 by hand: xx = (1+1+9)/3, xy = (2+0−6)/3, yy = (4+0+4)/3.
        let want = DMatrix::from_row_slice(2, 2, &[11.0 / 3.0, -4.0 / 3.0, -4.0 / 3.0, 8.0 / 3.0]);
        assert!((c - want).abs().max() < 1e-12);
    }

    #[test]
    fn an_overflowing_second_moment_is_called_overflow_and_a_degenerate_one_singular() {
        let err = ConstantBaseline::fit(&[vec![1e200, 1.0], vec![1.0, 2.0]]).unwrap_err().to_string();
        assert!(err.contains("overflows"), "{err}");
        let err = ConstantBaseline::fit(&[vec![1.0, 0.0], vec![2.0, 0.0]]).unwrap_err().to_string();
        assert!(err.contains("singular"), "{err}");
    }

    #[test]
    fn fitted_scale_maximises_the_likelihood() {
        let errors = vec![vec![1.0, 0.5], vec![-0.3, 2.0], vec![0.7, -1.1]];
        let covs = vec![DMatrix::from_row_slice(2, 2, &[0.5, 0.1, 0.1, 0.8]); 3];
        let c = fit_scale(&errors, &covs).unwrap();
        let ll = |c: f64| {
            let scaled: Vec<DMatrix<f64>> = covs.iter().map(|r| r * c).collect();
            crate::metrics::score(&errors, &scaled, None).unwrap().ll
        };
        assert!(ll(c) > ll(c * 1.01) && ll(c) > ll(c * 0.99), "c = {c} is not the maximum");
    }

    #[test]
    fn parses_methods() {
        assert_eq!(Method::parse("file:a/b.csv").unwrap(), Method::File("a/b.csv".into()));
        assert!(Method::parse("magic").is_err());
        assert_eq!(Method::parse("cello").unwrap(), Method::Cello);
        assert_eq!(Method::parse("dice+cramer-rao").unwrap().label(), "dice+cramer-rao");
    }

    #[test]
    fn the_methods_named_shift_are_those_that_read_the_shifts() {
        let names = ["constant", "cello", "oracle", "cramer-rao", "dice+cramer-rao", "cramer-rao+shift"];
        let names = names.iter().chain(&["dice+cramer-rao+shift", "file:a+shift.csv"]);
        for name in names {
            let m = Method::parse(name).unwrap();
            assert_eq!(m.uses_shifts(), name.contains("+shift") && !name.starts_with("file:"), "{name}");
        }
    }
}
