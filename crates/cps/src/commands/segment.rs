//! `cps segment` (being written).

use crate::cli::CliError;

/// Options of `cps segment`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `cps segment`.
///
/// # Errors
/// [`CliError`] (exit status 2 for bad input).
pub fn run(_args: &Args) -> Result<(), CliError> {
    Err(CliError::Failure("cps segment: not available yet".into()))
}
