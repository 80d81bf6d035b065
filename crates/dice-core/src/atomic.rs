//! Atomic file writes: the content goes to a temporary file in the same
//! directory, is flushed to disk, and is renamed over the target, so a reader
//! sees the old file or the new one, never half of one.
//!
//! It also holds the fault-injection hook the reliability tests kill dice with
//! ([`crash_point`]).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Mutex, OnceLock};

/// The environment variable that names a crash point: `NAME` or `NAME#N`.
pub const CRASH_AT_ENV: &str = "DICE_CRASH_AT";

/// Fault injection: when `DICE_CRASH_AT` is `NAME#N` (or `NAME`, meaning `#1`),
/// the process sends itself SIGKILL the N-th time it reaches the point `name`:
/// no destructor, flush or rename runs, exactly as if it were killed from outside
/// at that moment. Without the variable this is one cached comparison.
///
/// With `DICE_CRASH_SIGNAL=INT` (or `TERM`) it sends itself that signal instead
/// and waits there, as a process interrupted at that moment would be, for the
/// handler to end it.
///
/// The points are `tmp:FILE` (a temporary file of [`write_atomic_with`] is
/// complete but not yet renamed over `FILE`) and those named in `dice-train`'s
/// run directory and training loop.
pub fn crash_point(name: &str) {
    static TARGET: OnceLock<Option<(String, usize)>> = OnceLock::new();
    static HITS: AtomicUsize = AtomicUsize::new(0);
    let target = TARGET.get_or_init(|| {
        let spec = std::env::var(CRASH_AT_ENV).ok()?;
        Some(match spec.rsplit_once('#') {
            Some((point, n)) => (point.to_string(), n.parse().unwrap_or(1)),
            None => (spec, 1),
        })
    });
    if let Some((point, n)) = target
        && point == name
        && HITS.fetch_add(1, Ordering::SeqCst) + 1 == *n
    {
        let signal = match std::env::var("DICE_CRASH_SIGNAL").as_deref() {
            Ok("INT") => libc::SIGINT,
            Ok("TERM") => libc::SIGTERM,
            _ => libc::SIGKILL,
        };
        // SAFETY: kill(2) on our own pid has no memory-safety preconditions.
        unsafe {
            libc::kill(libc::getpid(), signal);
        }
        loop {
            std::thread::park();
        }
    }
}

/// A temporary path beside `path` (same directory, so the rename is atomic).
pub fn tmp_sibling(path: &Path) -> PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp-{}", std::process::id()))
}

/// Whether `path` is a temporary file of [`tmp_sibling`] (left behind by a process
/// killed before its rename).
pub fn is_temporary(path: &Path) -> bool {
    path.file_name().map(|n| n.to_string_lossy()).is_some_and(|n| n.starts_with('.') && n.contains(".tmp-"))
}

/// The files this process made and would leave half-done if it stopped now:
/// temporary files not yet renamed, a run's lock. [`remove_unfinished`] removes them.
fn unfinished() -> &'static Mutex<Vec<PathBuf>> {
    static PATHS: OnceLock<Mutex<Vec<PathBuf>>> = OnceLock::new();
    PATHS.get_or_init(|| Mutex::new(Vec::new()))
}

/// Records `path` as made by this process and not finished: removed by
/// [`remove_unfinished`] (the interrupt handler) until [`finished`] is called.
pub fn unfinished_file(path: &Path) {
    unfinished().lock().unwrap_or_else(|e| e.into_inner()).push(path.to_path_buf());
}

/// `path` is finished (renamed into place, or removed): an interrupt leaves it alone.
pub fn finished(path: &Path) {
    unfinished().lock().unwrap_or_else(|e| e.into_inner()).retain(|p| p != path);
}

/// Removes every file recorded by [`unfinished_file`] and not yet [`finished`]: what
/// the binary's SIGINT and SIGTERM handler calls before it exits.
pub fn remove_unfinished() {
    for path in unfinished().lock().unwrap_or_else(|e| e.into_inner()).drain(..) {
        let _ = std::fs::remove_file(path);
    }
}

/// What an output path names, decided before anything is written.
#[derive(Debug, PartialEq)]
enum Output {
    /// A new or regular file: written to a temporary file renamed over it.
    Replace(PathBuf),
    /// A character device or FIFO (`/dev/stdout`, `/dev/null`, a named pipe):
    /// written in place as a stream, never renamed over.
    Stream(PathBuf),
}

/// Classifies `path` as an output. A symbolic link is written through: the file
/// it points to is replaced and the link stays. A directory, a socket, a block
/// device or a link to nothing is refused.
fn output_kind(path: &Path) -> std::io::Result<Output> {
    use std::os::unix::fs::FileTypeExt;
    let refuse = |what: &str| Err(std::io::Error::other(format!("is {what}, not a file dice can write to")));
    let meta = match std::fs::symlink_metadata(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Output::Replace(path.to_path_buf())),
        other => other?,
    };
    let kind = meta.file_type();
    if kind.is_symlink() {
        return match std::fs::canonicalize(path) {
            Ok(real) => output_kind(&real),
            Err(_) => refuse("a symbolic link to nothing"),
        };
    }
    if kind.is_file() {
        Ok(Output::Replace(path.to_path_buf()))
    } else if kind.is_char_device() || kind.is_fifo() {
        Ok(Output::Stream(path.to_path_buf()))
    } else if kind.is_dir() {
        refuse("a directory")
    } else if kind.is_socket() {
        refuse("a socket")
    } else {
        refuse("a block device")
    }
}

/// Writes `bytes` to `path` atomically (see [`write_atomic_with`]).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    write_atomic_with(path, |f| f.write_all(bytes))
}

/// Lets `write` fill the file for `path`, then makes it appear there whole.
/// A new or regular `path` is written to a temporary file beside it, synced, and
/// renamed over it; on failure (or SIGINT/SIGTERM, through the binary's handler)
/// the temporary file is removed and `path` is left as it was. A symbolic link is
/// written through to its target. A character device or FIFO is written in place,
/// as a stream. A directory, socket or block device is refused before anything is written.
pub fn write_atomic_with(
    path: &Path,
    write: impl FnOnce(&mut std::fs::File) -> std::io::Result<()>,
) -> std::io::Result<()> {
    let target = match output_kind(path)? {
        Output::Stream(device) => {
            let mut file = std::fs::OpenOptions::new().write(true).open(device)?;
            return write(&mut file).and_then(|()| file.flush());
        }
        Output::Replace(target) => target,
    };
    let tmp = tmp_sibling(&target);
    unfinished_file(&tmp);
    let result = std::fs::File::create(&tmp).and_then(|mut file| {
        write(&mut file)?;
        file.sync_all()?;
        crash_point(&format!("tmp:{}", path.file_name().unwrap_or_default().to_string_lossy()));
        std::fs::rename(&tmp, &target)
    });
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    finished(&tmp);
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn failed_write_keeps_the_old_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f.txt");
        write_atomic(&path, b"good").unwrap();
        let err = write_atomic_with(&path, |f| {
            f.write_all(b"half")?;
            Err(std::io::Error::other("disk full"))
        });
        assert!(err.is_err());
        assert_eq!(std::fs::read(&path).unwrap(), b"good");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "temporary file left behind");
    }

    #[test]
    fn outputs_are_replaced_streamed_followed_or_refused_by_kind() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("f.txt");
        assert_eq!(output_kind(&file).unwrap(), Output::Replace(file.clone()));
        write_atomic(&file, b"old").unwrap();
        // A link is written through: the file it names is replaced, the link stays.
        let link = dir.path().join("link.txt");
        std::os::unix::fs::symlink(&file, &link).unwrap();
        write_atomic(&link, b"new").unwrap();
        assert!(std::fs::symlink_metadata(&link).unwrap().file_type().is_symlink());
        assert_eq!(std::fs::read(&file).unwrap(), b"new");
        // A device is a stream (classified only: the test never writes to /dev/null).
        assert_eq!(output_kind(Path::new("/dev/null")).unwrap(), Output::Stream("/dev/null".into()));
        // A FIFO is written in place, never renamed over.
        let fifo = dir.path().join("pipe");
        assert!(std::process::Command::new("mkfifo").arg(&fifo).status().unwrap().success());
        let reader = {
            let fifo = fifo.clone();
            std::thread::spawn(move || std::fs::read(fifo).unwrap())
        };
        write_atomic(&fifo, b"streamed").unwrap();
        assert_eq!(reader.join().unwrap(), b"streamed");
        use std::os::unix::fs::FileTypeExt;
        assert!(std::fs::symlink_metadata(&fifo).unwrap().file_type().is_fifo());
        // A folder and a dangling link are refused, and nothing is made.
        let err = write_atomic(dir.path(), b"x").unwrap_err().to_string();
        assert!(err.contains("is a directory"), "{err}");
        let dangling = dir.path().join("dangling");
        std::os::unix::fs::symlink(dir.path().join("none"), &dangling).unwrap();
        assert!(write_atomic(&dangling, b"x").unwrap_err().to_string().contains("link to nothing"));
        assert!(!dir.path().join("none").exists());
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names.len(), 4, "no temporary file left: {names:?}");
    }

    #[test]
    fn temporary_files_are_recognised() {
        assert!(is_temporary(Path::new(".model.json.tmp-123")));
        assert!(is_temporary(&tmp_sibling(Path::new("/x/metrics.csv"))));
        assert!(!is_temporary(Path::new("model.json")));
    }
}
