//! The error every file reader and writer of dice returns: which file, which
//! line where there is one, and what was expected.

use std::io::Read;
use std::path::{Path, PathBuf};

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

/// Opens `path` for reading if it is a regular file (or a link to one). A FIFO,
/// socket or device is refused by name before it is opened: opening a FIFO
/// would wait for a writer forever, and a device never ends.
pub fn open_regular(path: &Path) -> Result<std::fs::File, FileError> {
    let meta = std::fs::metadata(path).map_err(|e| FileError::Io(path.to_path_buf(), e))?;
    if meta.is_dir() {
        return Err(FileError::File(path.to_path_buf(), "is a directory, not a file".into()));
    }
    if !meta.is_file() {
        return Err(FileError::File(
            path.to_path_buf(),
            "is not a regular file (a FIFO, socket or device); dice reads regular files only".into(),
        ));
    }
    std::fs::File::open(path).map_err(|e| FileError::Io(path.to_path_buf(), e))
}

/// The bytes of the regular file `path` ([`open_regular`]).
pub fn read_regular(path: &Path) -> Result<Vec<u8>, FileError> {
    let mut bytes = Vec::new();
    open_regular(path)?.read_to_end(&mut bytes).map_err(|e| FileError::Io(path.to_path_buf(), e))?;
    Ok(bytes)
}

/// The text of the regular file `path` ([`open_regular`]).
pub fn read_regular_to_string(path: &Path) -> Result<String, FileError> {
    let mut text = String::new();
    open_regular(path)?.read_to_string(&mut text).map_err(|e| FileError::Io(path.to_path_buf(), e))?;
    Ok(text)
}
