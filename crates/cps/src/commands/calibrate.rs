//! `cps calibrate` (being written).

use crate::cli::CliError;

/// Options of `cps calibrate`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `cps calibrate`.
///
/// # Errors
/// [`CliError`] (exit status 2 for bad input).
pub fn run(_args: &Args) -> Result<(), CliError> {
    Err(CliError::Failure("cps calibrate: not available yet".into()))
}
