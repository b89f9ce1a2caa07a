//! The `tcf` command line: parses arguments, dispatches, maps errors to exit statuses.

use std::process::ExitCode;

use clap::Parser;

/// mimalloc: the fit allocates and frees the rows of hundreds of thousands of samples on
/// the worker threads every iteration, and frees many of them on another thread.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    let cli = tcf::cli::Cli::parse();
    match tcf::cli::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("tcf: {e}");
            ExitCode::from(u8::try_from(e.exit_status()).unwrap_or(1))
        }
    }
}
