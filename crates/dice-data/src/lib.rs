//! `dice-data` owns the data a model learns from: labelled datasets
//! (`labels.csv` + frames) and recorded sequences in evo's formats, TUM, KITTI
//! and EuRoC (association by timestamp, frame-to-frame relative-motion errors
//! for the camera's mounting), image preprocessing (greyscale,
//! resize, [0, 1]), frames decoded in parallel once per run, the deterministic
//! train/validation split, the covariance CSV, the
//! run directory (its manifest, lock, JSON files and `metrics.csv`): every file
//! a user scripts against is read and written here (through `dice-core`'s atomic
//! writes, re-exported as [`atomic`]).
//!
//! Every error names the file, and where there is one the line, that caused it.

pub mod bag;
pub mod bag_out;
pub mod covcsv;
pub mod dataset;
pub mod euroc;
pub mod frames;
pub mod kitti;
pub mod run;
pub mod split;
pub mod tum;

pub use dataset::{Dataset, Sample};

use std::path::PathBuf;

pub use dice_core::FileError;
pub use dice_core::atomic;

/// What can go wrong reading a dataset: a file (which one, which line, what was
/// expected), or a frame image it names.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// A problem with a file: it could not be read, or it is not what its format says.
    #[error(transparent)]
    File(#[from] FileError),
    /// A frame image could not be used.
    #[error("{}{}: frame {}: {message}", .labels.display(), line_suffix(*.line), .frame.display())]
    Frame {
        /// The file (or folder) that named the frame.
        labels: PathBuf,
        /// The line that named it, where there is one.
        line: Option<u64>,
        /// The frame's path.
        frame: PathBuf,
        /// What went wrong.
        message: String,
    },
}

fn line_suffix(line: Option<u64>) -> String {
    line.map(|l| format!(": line {l}")).unwrap_or_default()
}
