//! `dice-sim` owns the data generators. [`light`] is the simulated light sensor
//! of Sec. IV: a position sensor whose error covariance is a non-linear
//! function of the brightness map around it (Eq. 14), observed through the map
//! patch around the position (Eq. 16). The downward-camera visual odometry
//! sensor of Sec. V comes later.
//!
//! Generators are seeded (ChaCha8) and reproducible across platforms.

pub mod light;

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
