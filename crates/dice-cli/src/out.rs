//! Standard output without panics: `println!` panics when stdout is a pipe whose
//! reader has gone or a full disk. What a command prints as its result goes
//! through [`line`], whose error `main` reports (a reader that went away ends the
//! output quietly); what only reports on work already kept on disk (training's
//! summary) goes through [`note`], which never stops that work.

use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};

/// Writes `text` and a newline to stdout, and flushes it; an error says it was stdout
/// (and keeps its kind, by which `main` knows a closed pipe).
pub fn line(text: impl std::fmt::Display) -> std::io::Result<()> {
    let mut out = std::io::stdout().lock();
    writeln!(out, "{text}")
        .and_then(|()| out.flush())
        .map_err(|e| std::io::Error::new(e.kind(), format!("writing to stdout: {e}")))
}

/// [`line`] for a report beside work that is kept whatever stdout does: a failed
/// write is said once on stderr (nothing is said for a reader that went away).
pub fn note(text: impl std::fmt::Display) {
    static SAID: AtomicBool = AtomicBool::new(false);
    if let Err(e) = line(text)
        && e.kind() != std::io::ErrorKind::BrokenPipe
        && !SAID.swap(true, Ordering::Relaxed)
    {
        eprintln!("dice: warning: {e} (the work goes on; its results are in its files)");
    }
}
