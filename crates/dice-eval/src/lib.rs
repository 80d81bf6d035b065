//! `dice-eval` owns how covariances are judged and what they are compared
//! with: the metrics of docs/guide.md (mean log-likelihood, KL divergence of Eq. 5,
//! NEES and χ² coverage), the baselines (the constant covariance fitted on the
//! training errors, the `oracle` true covariance, a covariance CSV such as a
//! sensor's own Cramér–Rao bound), CELLO (Vega-Brown et al., ICRA 2013, in
//! [`cello`]), the scale fit, the covariance CSV format itself, and the
//! loop-closure experiment that judges covariances by the trajectory they give
//! (Eq. 17 and Table II, in [`trajectory`]), and the likelihood of errors that come
//! in runs ([`sequence`]).

pub mod baseline;
pub mod cello;
pub mod metrics;
pub mod sequence;
pub mod trajectory;

/// What can go wrong scoring covariances.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// Inputs that cannot be scored.
    #[error("{0}")]
    Invalid(String),
}
