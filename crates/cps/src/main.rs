//! The `cps` program: the CPS experiments end to end.
//!
//! Run `cps --help` for the subcommands. Without a subcommand, `cps` runs `run-all` on the
//! default CPS-like dataset (generated on first use into `cache/`).
//!
//! Exit status: 0 on success, 2 on bad input (missing or malformed file, wrong format
//! version, unreadable image, …) with one line on stderr naming the file and the problem,
//! 1 on any other failure.

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let cli = cps::cli::Cli::parse();
    match cps::cli::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let code = e.exit_code();
            eprintln!("cps: error: {e}");
            ExitCode::from(code)
        }
    }
}
