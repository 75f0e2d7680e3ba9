//! The file-facing subcommands of the `cps` program: `import`, `calibrate`, `segment` and
//! `edges`. Each module holds its clap arguments and its `run` function; the JSON they write
//! is documented in `docs/outputs.md`.
//!
//! Every subcommand follows the same discipline (issue 10 item 8, issue 12 item 2): all
//! inputs are read and checked, and every result computed, **before** the first output file
//! is written; outputs are written atomically ([`crate::io::write_json`]); bad input is a
//! [`CliError::Input`] (exit status 2) whose one line names the file and the problem.

use std::path::Path;

use crate::cli::{CliError, one_line};

pub mod calibrate;
pub mod edges;
pub mod import;
pub mod segment;

/// A bad-input error naming `path`.
pub(crate) fn input(path: &Path, message: impl std::fmt::Display) -> CliError {
    CliError::Input(format!("{}: {message}", path.display()))
}

/// A bad-input error from a library error, prefixed with `path` unless the message already
/// names it.
pub(crate) fn input_from(path: &Path, e: &dyn std::error::Error) -> CliError {
    let msg = one_line(e);
    let p = path.display().to_string();
    if msg.contains(&p) {
        CliError::Input(msg)
    } else {
        CliError::Input(format!("{p}: {msg}"))
    }
}

/// Checks that `path` is an existing, non-empty regular file.
pub(crate) fn check_file(path: &Path) -> Result<(), CliError> {
    let meta = std::fs::metadata(path).map_err(|e| match e.kind() {
        std::io::ErrorKind::NotFound => input(path, "no such file"),
        _ => input(path, e),
    })?;
    if meta.is_dir() {
        return Err(input(path, "is a directory, expected a file"));
    }
    if meta.len() == 0 {
        return Err(input(path, "empty file"));
    }
    Ok(())
}

/// Checks that `path` is an existing directory.
pub(crate) fn check_dir(path: &Path) -> Result<(), CliError> {
    if !path.exists() {
        return Err(input(path, "no such directory"));
    }
    if !path.is_dir() {
        return Err(input(path, "not a directory"));
    }
    Ok(())
}

/// Reads a JSON file into `T`, with one-line errors naming the file (missing, directory,
/// empty, truncated, malformed, numbers out of range).
pub(crate) fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, CliError> {
    check_file(path)?;
    let text = std::fs::read_to_string(path).map_err(|e| input(path, e))?;
    serde_json::from_str(&text).map_err(|e| input(path, format!("invalid JSON: {e}")))
}

/// A plain text table: a header row and right-aligned value columns.
pub(crate) fn table(header: &[&str], rows: &[Vec<String>]) -> String {
    let n = header.len();
    let mut w: Vec<usize> = header.iter().map(|h| h.chars().count()).collect();
    for r in rows {
        for (i, c) in r.iter().enumerate().take(n) {
            w[i] = w[i].max(c.chars().count());
        }
    }
    let mut s = String::new();
    let line = |cells: &mut dyn Iterator<Item = String>, s: &mut String| {
        let parts: Vec<String> = cells
            .enumerate()
            .map(|(i, c)| {
                let pad = w[i].saturating_sub(c.chars().count());
                if i == 0 {
                    format!("{c}{}", " ".repeat(pad))
                } else {
                    format!("{}{c}", " ".repeat(pad))
                }
            })
            .collect();
        s.push_str(parts.join("  ").trim_end());
        s.push('\n');
    };
    line(&mut header.iter().map(|h| (*h).to_owned()), &mut s);
    for r in rows {
        line(&mut r.iter().cloned(), &mut s);
    }
    s
}
