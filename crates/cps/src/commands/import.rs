//! `cps import` (being written).

use crate::cli::CliError;

/// Options of `cps import`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `cps import`.
///
/// # Errors
/// [`CliError`] (exit status 2 for bad input).
pub fn run(_args: &Args) -> Result<(), CliError> {
    Err(CliError::Failure("cps import: not available yet".into()))
}
