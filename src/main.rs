//! The `tcf` command line: parses arguments, dispatches, maps errors to exit statuses.

use std::process::ExitCode;

use clap::Parser;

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
