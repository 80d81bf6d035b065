//! The `dice` binary: parses the command line and hands each subcommand to
//! its module under `commands/`. All the work is in the libraries; this crate
//! turns their errors into one message and an exit status, and draws progress
//! on stderr.

/// `eprintln!` that never panics: the standard one panics when stderr is a closed pipe
/// or a full disk (`dice train … 2>&1 | head -1`), which would stop a training part-way.
/// A message that cannot be written is dropped; the work and its files go on.
macro_rules! eprintln {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($arg)*);
    }};
}

mod backend;
mod cli;
mod commands;
mod out;
mod progress;

use clap::Parser;

/// mimalloc keeps freed memory for reuse. With the system allocator of glibc
/// every large tensor of a batch is a fresh mmap, and its page faults cost
/// training about 40 % of its speed here (scripts/bench.sh, issue 5).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() {
    let args = cli::Cli::parse();
    // Ctrl-C or SIGTERM: remove the temporary files and the lock this process made
    // (no output is left half-written; the previous file stays), then exit as
    // interrupted. Training resumes from its last complete epoch, as after kill -9.
    ctrlc::set_handler(|| {
        dice_data::atomic::remove_unfinished();
        std::process::exit(130);
    })
    .expect("the interrupt handler is installed once");
    if let Err(err) = commands::run(args) {
        // A reader that went away (`dice predict … | head -1`) ends the output quietly.
        if is_broken_pipe(&err) {
            std::process::exit(0);
        }
        eprintln!("dice: error: {err}");
        // A cause the message above already quotes (a file error names its I/O error) is not repeated.
        let mut shown = err.to_string();
        for cause in err.chain().skip(1).map(|c| c.to_string()) {
            if !shown.contains(&cause) {
                eprintln!("  caused by: {cause}");
                shown += &cause;
            }
        }
        std::process::exit(1);
    }
}

/// Whether `err` comes from writing to a pipe whose reader has gone (directly, or
/// through the CSV writer, whose error hides its cause from the chain).
fn is_broken_pipe(err: &anyhow::Error) -> bool {
    let broken = |e: &std::io::Error| e.kind() == std::io::ErrorKind::BrokenPipe;
    err.chain().any(|c| {
        c.downcast_ref::<std::io::Error>().is_some_and(broken)
            || c.downcast_ref::<csv::Error>().is_some_and(|e| matches!(e.kind(), csv::ErrorKind::Io(io) if broken(io)))
    })
}
