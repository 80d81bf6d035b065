//! The `dice` binary: parses the command line and hands each subcommand to
//! its module under `commands/`. All the work is in the libraries; this crate
//! turns their errors into one message and an exit status, and draws progress
//! on stderr.

mod backend;
mod cli;
mod commands;
mod progress;

use clap::Parser;

/// mimalloc keeps freed memory for reuse. With the system allocator of glibc
/// every large tensor of a batch is a fresh mmap, and its page faults cost
/// training about 40 % of its speed here (scripts/bench.sh, issue 5).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() {
    let args = cli::Cli::parse();
    if let Err(err) = commands::run(args) {
        eprintln!("dice: error: {err}");
        for cause in err.chain().skip(1) {
            eprintln!("  caused by: {cause}");
        }
        std::process::exit(1);
    }
}
