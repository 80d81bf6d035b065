//! `dice-sim` owns the data generators. [`light`] is the simulated light sensor
//! of Sec. IV: a position sensor whose error covariance is a non-linear
//! function of the brightness map around it (Eq. 14), observed through the map
//! patch around the position (Eq. 16). [`vo`] is the visual-odometry sensor of
//! Sec. V: a downward camera over a textured floor whose motion a real direct
//! alignment estimates.
//!
//! Generators are seeded (ChaCha8) and reproducible across platforms.

pub mod light;
pub mod vo;

use std::path::PathBuf;

/// What can go wrong generating a dataset.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A file could not be written.
    #[error("{}: {}", .0.display(), .1)]
    Io(PathBuf, #[source] std::io::Error),
    /// Parameters that cannot be simulated.
    #[error("{0}")]
    Invalid(String),
}
