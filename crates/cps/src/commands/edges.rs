//! `cps edges` (being written).

use crate::cli::CliError;

/// Options of `cps edges`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `cps edges`.
///
/// # Errors
/// [`CliError`] (exit status 2 for bad input).
pub fn run(_args: &Args) -> Result<(), CliError> {
    Err(CliError::Failure("cps edges: not available yet".into()))
}
