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

/// Fails unless `out` is a new or empty folder: a simulated data set is written whole
/// into a folder of its own, never among a user's files or over an earlier data set.
fn check_new_or_empty(out: &std::path::Path) -> Result<(), SimError> {
    let entries = match std::fs::read_dir(out) {
        // A link to nothing is there, though not found: the folder could not be made.
        Err(e) if e.kind() == std::io::ErrorKind::NotFound && std::fs::symlink_metadata(out).is_ok() => {
            return Err(SimError::Invalid(format!(
                "{}: is a symbolic link to nothing; a simulated data set goes into a new or empty folder",
                out.display()
            )));
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(SimError::Io(out.to_path_buf(), e)),
        Ok(entries) => entries,
    };
    if entries.count() > 0 {
        return Err(SimError::Invalid(format!(
            "{}: is not empty; a simulated data set goes into a new or empty folder (nothing in it was touched)",
            out.display()
        )));
    }
    Ok(())
}
