//! `dice-train` owns training: the config (`configs/*.json`), the run
//! directory (what a trained model keeps: weights, metadata, baselines,
//! metrics, checkpoints), and the loop that minimises the Eq. 13 loss with SGD
//! (Nesterov) or Adam, with validation, early stopping and resumption.
//!
//! It is its own crate because it is the one place where the model
//! (`dice-model`), the data (`dice-data`) and the baselines (`dice-eval`) meet,
//! as the training module does in Burn's examples. It reports progress through
//! a callback and never prints.

pub mod config;
pub mod fit;
pub mod run;

pub use config::{GuardConfig, LearningRateSchedule, MirrorSigns, OptimizerConfig, TrainConfig, ValidationSplit};
pub use fit::{Event, MetricsRow, fit};
pub use run::RunDir;

use std::path::PathBuf;

/// What can go wrong training.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// A config or run file could not be read or written.
    #[error("{}: {}", .0.display(), .1)]
    Io(PathBuf, #[source] std::io::Error),
    /// A config or run file was read but is invalid.
    #[error("{}: {}", .0.display(), .1)]
    Invalid(PathBuf, String),
    /// The loss became NaN or infinite.
    #[error(
        "the training loss is not finite ({loss}) at epoch {epoch}, batch {batch}; \
         the last good checkpoint is kept (try a smaller learning rate)"
    )]
    NonFinite {
        /// 1-based epoch.
        epoch: usize,
        /// 1-based batch within the epoch.
        batch: usize,
        /// The loss value.
        loss: f64,
    },
    /// An error from the model.
    #[error(transparent)]
    Model(#[from] dice_model::ModelError),
    /// An error from the data.
    #[error(transparent)]
    Data(#[from] dice_data::DataError),
    /// An error from the baselines.
    #[error(transparent)]
    Eval(#[from] dice_eval::EvalError),
}
