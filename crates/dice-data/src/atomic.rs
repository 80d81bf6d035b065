//! Atomic file writes: the content goes to a temporary file in the same
//! directory, is flushed to disk, and is renamed over the target, so a reader
//! sees the old file or the new one, never half of one.
//!
//! It also holds the fault-injection hook the reliability tests kill dice with
//! ([`crash_point`]).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicUsize, Ordering};

/// The environment variable that names a crash point: `NAME` or `NAME#N`.
pub const CRASH_AT_ENV: &str = "DICE_CRASH_AT";

/// Fault injection: when `DICE_CRASH_AT` is `NAME#N` (or `NAME`, meaning `#1`),
/// the process sends itself SIGKILL the N-th time it reaches the point `name`:
/// no destructor, flush or rename runs, exactly as if it were killed from outside
/// at that moment. Without the variable this is one cached comparison.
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
        // SAFETY: kill(2) on our own pid has no memory-safety preconditions.
        unsafe {
            libc::kill(libc::getpid(), libc::SIGKILL);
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

/// Writes `bytes` to `path` atomically.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    write_atomic_with(path, |tmp| {
        let mut f = std::fs::File::create(tmp)?;
        f.write_all(bytes)?;
        f.sync_all()
    })
}

/// Lets `write` create the file at a temporary path, then renames it over `path`.
/// On failure the temporary file is removed and `path` is left as it was.
pub fn write_atomic_with(path: &Path, write: impl FnOnce(&Path) -> std::io::Result<()>) -> std::io::Result<()> {
    let tmp = tmp_sibling(path);
    let result = write(&tmp).and_then(|()| {
        crash_point(&format!("tmp:{}", path.file_name().unwrap_or_default().to_string_lossy()));
        std::fs::rename(&tmp, path)
    });
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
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
        let err = write_atomic_with(&path, |tmp| {
            std::fs::write(tmp, b"half")?;
            Err(std::io::Error::other("disk full"))
        });
        assert!(err.is_err());
        assert_eq!(std::fs::read(&path).unwrap(), b"good");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "temporary file left behind");
    }

    #[test]
    fn temporary_files_are_recognised() {
        assert!(is_temporary(Path::new(".model.json.tmp-123")));
        assert!(is_temporary(&tmp_sibling(Path::new("/x/metrics.csv"))));
        assert!(!is_temporary(Path::new("model.json")));
    }
}
