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

/// Records `path` (a file, or a temporary folder) as made by this process and not
/// finished: removed by [`remove_unfinished`] (the interrupt handler) until [`finished`]
/// is called.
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
        if std::fs::symlink_metadata(&path).is_ok_and(|m| m.is_dir()) {
            let _ = std::fs::remove_dir_all(path);
        } else {
            let _ = std::fs::remove_file(path);
        }
    }
}

/// What the running command reads (its data, runs, configs and input files), resolved:
/// [`write_atomic_with`] writes nothing inside them, whatever path or link leads there.
fn protected() -> &'static Mutex<Vec<PathBuf>> {
    static PATHS: OnceLock<Mutex<Vec<PathBuf>>> = OnceLock::new();
    PATHS.get_or_init(|| Mutex::new(Vec::new()))
}

/// Records `inputs` (those that exist) as what this process reads: from now on no
/// file inside any of them is replaced, whether through a symbolic link in an output
/// folder, an output path that leads back into the input, or any other way. (A new
/// file may be added, as `dice labels -o SEQUENCE/labels.csv` adds one.)
pub fn protect_inputs(inputs: &[&Path]) {
    let mut paths = protected().lock().unwrap_or_else(|e| e.into_inner());
    paths.extend(inputs.iter().filter_map(|p| p.canonicalize().ok()));
}

/// The outputs this process makes (a run it trains, a figure it draws), resolved: a
/// file there is its own to replace even inside an input (a run kept in its data folder).
fn own_outputs() -> &'static Mutex<Vec<PathBuf>> {
    static PATHS: OnceLock<Mutex<Vec<PathBuf>>> = OnceLock::new();
    PATHS.get_or_init(|| Mutex::new(Vec::new()))
}

/// Records `path` (a folder or a file) as this process's own output: [`check_outside_inputs`]
/// lets it replace what lies there, where nothing read can be (a link from there into an
/// input still leads into the input, and is refused).
pub fn own_output(path: &Path) -> std::io::Result<()> {
    let real = resolved(path)?;
    own_outputs().lock().unwrap_or_else(|e| e.into_inner()).push(real);
    Ok(())
}

/// Fails where `target` is an existing file inside an input recorded by
/// [`protect_inputs`], whatever links lead there, unless it lies in an [`own_output`].
pub fn check_outside_inputs(target: &Path) -> std::io::Result<()> {
    let real = resolved(target)?;
    if !real.exists() {
        return Ok(());
    }
    if own_outputs().lock().unwrap_or_else(|e| e.into_inner()).iter().any(|own| real.starts_with(own)) {
        return Ok(());
    }
    let paths = protected().lock().unwrap_or_else(|e| e.into_inner());
    match paths.iter().find(|input| real.starts_with(input)) {
        Some(input) => Err(std::io::Error::other(format!(
            "leads to {}, inside {}, which the command reads: dice does not write into its inputs",
            real.display(),
            input.display()
        ))),
        None => Ok(()),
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
            // /dev/stdout into a pipe: a link to `pipe:[N]`, which has no path but is open.
            Err(_) => match std::fs::metadata(path) {
                Ok(m) if m.file_type().is_fifo() || m.file_type().is_char_device() => {
                    Ok(Output::Stream(path.to_path_buf()))
                }
                _ => refuse("a symbolic link to nothing"),
            },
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

/// The file that marks a folder as one dice made for a command's outputs
/// (`trajectory --out` and `--g2o`, `eval --plots`), so that a later run of a
/// command may write there again.
pub const OUTPUT_MARKER: &str = ".dice-output";

/// `path` made absolute with every link and `..` resolved, component by component:
/// each part that exists is resolved as the system resolves it (a link followed, then
/// `..` its target's parent), and a `..` after a part that does not exist removes
/// that part, as it would once it is made (`new/../data` is `data`).
pub fn resolved(path: &Path) -> std::io::Result<PathBuf> {
    let mut real = PathBuf::new();
    for part in std::path::absolute(path)?.components() {
        match part {
            std::path::Component::ParentDir => {
                real.pop();
            }
            std::path::Component::CurDir => {}
            other => {
                real.push(other);
                // A link that names no path (/dev/stdout into a pipe) stays as written.
                if real.exists()
                    && let Ok(canonical) = real.canonicalize()
                {
                    real = canonical;
                }
            }
        }
    }
    Ok(real)
}

/// Makes `dir` the folder of a command's outputs before anything is written: a new
/// folder is created, and an empty one or one dice made before (it holds
/// [`OUTPUT_MARKER`]) is taken; a folder with anything else in it is the user's and is
/// refused, untouched, as is a `dir` that is, or lies inside, one of `inputs` (what
/// the command reads). The marker is written into the folder taken.
pub fn prepare_output_dir(dir: &Path, inputs: &[&Path]) -> std::io::Result<()> {
    let refuse = |m: String| Err(std::io::Error::other(m));
    if let Some(input) = input_holding(dir, inputs)? {
        return refuse(format!(
            "lies inside {}, which the command reads: give an output folder elsewhere",
            input.display()
        ));
    }
    match std::fs::metadata(dir) {
        // Made as given, since the command writes through `dir`.
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => std::fs::create_dir_all(dir)?,
        Err(e) => return Err(e),
        Ok(meta) if !meta.is_dir() => return refuse("is not a folder".into()),
        Ok(_) => {
            let empty = std::fs::read_dir(dir)?.next().is_none();
            if !empty && !dir.join(OUTPUT_MARKER).is_file() {
                return refuse(format!(
                    "holds files dice did not write (no {OUTPUT_MARKER} of an earlier output): give a new or empty \
                     folder; nothing in it was touched"
                ));
            }
        }
    }
    write_atomic(&dir.join(OUTPUT_MARKER), b"a folder of dice's outputs: a later dice command may replace them\n")
}

/// The first of `inputs` (those that exist) that is, or holds, `path`, both [`resolved`].
pub fn input_holding<'a>(path: &Path, inputs: &[&'a Path]) -> std::io::Result<Option<&'a Path>> {
    let real = resolved(path)?;
    Ok(inputs.iter().copied().find(|input| input.canonicalize().is_ok_and(|read| real.starts_with(read))))
}

/// Writes `bytes` to `path` atomically (see [`write_atomic_with`]).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    write_atomic_with(path, |f| f.write_all(bytes))
}

/// Lets `write` fill the file for `path`, then makes it appear there whole.
/// A new or regular `path` is written to a temporary file beside it, synced, and
/// renamed over it, with the permissions of the file it replaces; on failure (or
/// SIGINT/SIGTERM, through the binary's handler) the temporary file is removed and
/// `path` is left as it was. A write-protected file is not replaced. A symbolic link
/// is written through to its target, unless that lies inside what the command reads
/// ([`protect_inputs`]). A character device or FIFO is written in place,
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
    check_outside_inputs(&target)?;
    let kept = match std::fs::metadata(&target) {
        Ok(meta) if meta.permissions().readonly() => {
            return Err(std::io::Error::new(
                std::io::ErrorKind::PermissionDenied,
                "is write-protected: dice does not replace it",
            ));
        }
        Ok(meta) => Some(meta.permissions()),
        Err(_) => None,
    };
    let tmp = tmp_sibling(&target);
    unfinished_file(&tmp);
    let result = std::fs::File::create(&tmp).and_then(|mut file| {
        if let Some(permissions) = kept {
            file.set_permissions(permissions)?;
        }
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
    fn a_replaced_file_keeps_its_permissions_and_a_write_protected_one_is_kept() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f.csv");
        std::fs::write(&path, b"old").unwrap();
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o640)).unwrap();
        write_atomic(&path, b"new").unwrap();
        assert_eq!(std::fs::metadata(&path).unwrap().permissions().mode() & 0o777, 0o640);
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o444)).unwrap();
        let err = write_atomic(&path, b"newer").unwrap_err().to_string();
        assert!(err.contains("write-protected"), "{err}");
        assert_eq!(std::fs::read(&path).unwrap(), b"new");
    }

    #[test]
    fn an_output_folder_is_new_empty_or_dices_own_and_never_inside_an_input() {
        let dir = tempfile::tempdir().unwrap();
        let fresh = dir.path().join("a/b");
        prepare_output_dir(&fresh, &[]).unwrap();
        assert!(fresh.join(OUTPUT_MARKER).is_file());
        std::fs::write(fresh.join("dice.txt"), b"earlier").unwrap();
        prepare_output_dir(&fresh, &[]).unwrap(); // dice's own, again
        let users = dir.path().join("users");
        std::fs::create_dir(&users).unwrap();
        std::fs::write(users.join("groundtruth.txt"), b"mine").unwrap();
        let err = prepare_output_dir(&users, &[]).unwrap_err().to_string();
        assert!(err.contains("holds files dice did not write"), "{err}");
        assert_eq!(std::fs::read_dir(&users).unwrap().count(), 1, "nothing written into it");
        let err = prepare_output_dir(&users.join("out"), &[&users]).unwrap_err().to_string();
        assert!(err.contains("lies inside") && err.contains("which the command reads"), "{err}");
        // Through a folder that does not exist yet and back, and through a link.
        let err = prepare_output_dir(&dir.path().join("new/../users/out"), &[&users]).unwrap_err().to_string();
        assert!(err.contains("lies inside"), "{err}");
        std::os::unix::fs::symlink(&users, dir.path().join("link")).unwrap();
        let err = prepare_output_dir(&dir.path().join("link/out"), &[&users]).unwrap_err().to_string();
        assert!(err.contains("lies inside"), "{err}");
        assert!(!dir.path().join("new").exists());
        assert!(!users.join("out").exists());
        std::fs::create_dir(dir.path().join("empty")).unwrap();
        prepare_output_dir(&dir.path().join("empty"), &[&users]).unwrap();
    }

    #[test]
    fn no_path_or_link_writes_into_a_protected_input() {
        let dir = tempfile::tempdir().unwrap();
        let input = dir.path().join("sequence");
        std::fs::create_dir(&input).unwrap();
        std::fs::write(input.join("groundtruth.txt"), "truth").unwrap();
        let out = dir.path().join("out");
        std::fs::create_dir(&out).unwrap();
        std::os::unix::fs::symlink(input.join("groundtruth.txt"), out.join("groundtruth.txt")).unwrap();
        // Before the input is protected, a link is written through (as documented) ...
        write_atomic(&out.join("groundtruth.txt"), b"through").unwrap();
        assert_eq!(std::fs::read_to_string(input.join("groundtruth.txt")).unwrap(), "through");
        std::fs::write(input.join("groundtruth.txt"), "truth").unwrap();
        protect_inputs(&[&input]);
        // ... after, neither the link nor a path leading back into the input replaces
        // what the input holds; a new file may be added beside it.
        let err = write_atomic(&out.join("groundtruth.txt"), b"replaced").unwrap_err();
        assert!(err.to_string().contains("which the command reads"), "{err}");
        assert!(write_atomic(&out.join("../sequence/groundtruth.txt"), b"x").is_err());
        assert_eq!(std::fs::read_to_string(input.join("groundtruth.txt")).unwrap(), "truth");
        write_atomic(&out.join("../sequence/labels.csv"), b"x").unwrap();
        write_atomic(&out.join("fine.txt"), b"x").unwrap();
        // A folder of the process's own output inside the input (a run kept in its data
        // folder) is its own to replace; a link from it into the input is still refused.
        let run = input.join("run");
        std::fs::create_dir(&run).unwrap();
        std::fs::write(run.join("manifest.json"), "{}").unwrap();
        own_output(&run).unwrap();
        write_atomic(&run.join("manifest.json"), b"{ }").unwrap();
        std::os::unix::fs::symlink(input.join("groundtruth.txt"), run.join("truth.txt")).unwrap();
        assert!(write_atomic(&run.join("truth.txt"), b"x").is_err());
        assert_eq!(std::fs::read_to_string(input.join("groundtruth.txt")).unwrap(), "truth");
    }

    #[test]
    fn temporary_files_are_recognised() {
        assert!(is_temporary(Path::new(".model.json.tmp-123")));
        assert!(is_temporary(&tmp_sibling(Path::new("/x/metrics.csv"))));
        assert!(!is_temporary(Path::new("model.json")));
    }
}
