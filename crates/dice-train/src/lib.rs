//! `dice-train` owns what a user calls to train a model and to use it: the
//! config (`configs/*.json`), the run directory (what a trained model keeps:
//! weights, metadata, baselines, metrics, checkpoints), the loop that
//! minimises the Eq. 13 loss (or, for the sequence model, the conditional
//! likelihood of each error given the one before) with SGD (Nesterov) or Adam, with validation,
//! early stopping and resumption, the whole job of `dice train` as one call
//! ([`train`], [`fine_tune`], [`resume`]), and the [`Predictor`] that opens a
//! run and gives the covariance of a frame.
//!
//! It is its own crate because it is the one place where the model
//! (`dice-model`), the data (`dice-data`) and the baselines (`dice-eval`) meet,
//! as the training module does in Burn's examples. It reports progress through
//! a callback and never prints.
//!
//! Training on a labelled data set and predicting one of its images, from Rust
//! (`cargo test --doc` runs this):
//!
//! ```
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! # let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
//! # let out = tempfile::tempdir()?;
//! use burn::tensor::Device;
//! use dice_data::{dataset::read_dataset, tum::ReadOptions};
//! use dice_train::{Job, Predictor, TrainConfig};
//!
//! let device = Device::flex();
//! let mut config = TrainConfig::load(&root.join("configs/light.json"))?;
//! config.epochs = 2;
//! let data = read_dataset(&root.join("data-fixtures/light-train"), &ReadOptions::default())?;
//! let run = out.path().join("run");
//! let job = Job { config: &config, data: &data, read: &ReadOptions::default(), out: &run };
//! dice_train::train(job, &device, &mut |_progress| {})?;
//!
//! // The run's method (model.json's; the config's default, `dice`, takes no bound or shift).
//! let predictor = Predictor::open(&run, &device)?;
//! let image = image::open(root.join("data-fixtures/light-test/frames/000000.png"))?;
//! let r = predictor.predict_frame(&[&image], None, None)?;
//! assert_eq!((r.nrows(), r.ncols()), (predictor.p(), predictor.p()));
//! assert!(r.cholesky().is_some(), "R is positive definite");
//! # Ok(())
//! # }
//! ```

/// The README's Rust example, compiled by `cargo test --doc`.
#[cfg(doctest)]
#[doc = include_str!("../../../README.md")]
pub struct ReadmeExamples;

mod batcher;
mod config;
mod fit;
mod pipeline;
mod predictor;
mod run;

pub use config::{GuardConfig, LearningRateSchedule, Loss, MirrorSigns, OptimizerConfig, TrainConfig, ValidationSplit};
pub use pipeline::{fine_tune, resume, train};
pub use predictor::Predictor;

// The types of the API's signatures: what a job is made of and reports, and what a
// predictor takes and gives.
pub use dice_model::{Combination, Target};
pub use fit::Event;
pub use pipeline::{Job, MemberOutcome, Progress, ResumeOverrides, TrainOutcome};
pub use predictor::{Calibration, CarryOvers, Covariances, MethodInputs};

/// What can go wrong training.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// A config or run file could not be read or written, or is invalid.
    #[error(transparent)]
    File(#[from] dice_core::FileError),
    /// Data, a model and a request that do not fit together.
    #[error("{0}")]
    Mismatch(String),
    /// An input frame that cannot be used.
    #[error("{0}")]
    Input(String),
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
