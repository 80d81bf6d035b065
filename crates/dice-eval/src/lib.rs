//! `dice-eval` owns how covariances are judged and what they are compared
//! with: the metrics of DESIGN.md (mean log-likelihood, KL divergence of Eq. 5,
//! NEES and χ² coverage), the baselines (the constant covariance fitted on the
//! training errors, the `oracle` true covariance, a covariance CSV such as a
//! sensor's own Cramér–Rao bound), CELLO (Vega-Brown et al., ICRA 2013, in
//! [`cello`]), the scale fit, the covariance CSV format itself, and the
//! loop-closure experiment that judges covariances by the trajectory they give
//! (Eq. 17 and Table II, in [`trajectory`]).

pub mod baseline;
pub mod cello;
pub mod covcsv;
pub mod metrics;
pub mod trajectory;

use std::path::PathBuf;

/// What can go wrong scoring or reading covariances.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A file could not be read or written.
    #[error("{}: {}", .0.display(), .1)]
    Io(PathBuf, #[source] std::io::Error),
    /// A problem with a file as a whole.
    #[error("{}: {}", .0.display(), .1)]
    File(PathBuf, String),
    /// A problem on one line of a file (1-based, header included).
    #[error("{}: line {line}: {message}", .path.display())]
    Line {
        /// The file.
        path: PathBuf,
        /// Its line.
        line: u64,
        /// What was expected.
        message: String,
    },
    /// Inputs that cannot be scored.
    #[error("{0}")]
    Invalid(String),
}
