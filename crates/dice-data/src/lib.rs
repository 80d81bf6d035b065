//! `dice-data` owns the data a model learns from: labelled datasets
//! (`labels.csv` + frames) and TUM-style sequences (association by timestamp,
//! frame-to-frame relative-motion errors), image preprocessing (greyscale,
//! resize, [0, 1]), frames decoded in parallel once per run, the deterministic
//! train/validation split, the batcher that feeds Burn, and atomic file writes.
//!
//! Every error names the file, and where there is one the line, that caused it.

pub mod atomic;
pub mod batcher;
pub mod dataset;
pub mod frames;
pub mod split;
pub mod tum;

pub use dataset::{Dataset, Sample};

use std::path::PathBuf;

/// What can go wrong reading a dataset. Line numbers are 1-based, header included.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// The file could not be opened or read.
    #[error("{}: {}", .0.display(), .1)]
    Io(PathBuf, #[source] std::io::Error),
    /// A problem with the file as a whole (a missing column, no rows).
    #[error("{}: {}", .0.display(), .1)]
    File(PathBuf, String),
    /// A problem on one line of the file.
    #[error("{}: line {line}: {message}", .path.display())]
    Line {
        /// The file.
        path: PathBuf,
        /// Its line, 1-based.
        line: u64,
        /// What was expected and what was found.
        message: String,
    },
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
