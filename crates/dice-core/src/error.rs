//! The error every file reader and writer of dice returns: which file, which
//! line where there is one, and what was expected.

use std::path::PathBuf;

/// What can go wrong with a file. Line numbers are 1-based, header included.
#[derive(Debug, thiserror::Error)]
pub enum FileError {
    /// The file could not be opened, read or written.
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
}
