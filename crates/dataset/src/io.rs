//! File helpers: atomic writes, transparent gzip reading, whitespace-separated text.

use std::fs;
use std::io::{Read, Write};
use std::path::Path;

use crate::error::{DatasetError, Result};

/// Writes `bytes` to `path` atomically: into a temporary file in the same directory, flushed
/// to disk, then renamed over `path` (so a reader never sees a half-written file). Creates the
/// parent directories.
///
/// # Errors
/// [`DatasetError::Io`] naming the file.
pub fn write_file_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => std::path::PathBuf::from("."),
    };
    fs::create_dir_all(&parent).map_err(|e| DatasetError::io(&parent, e))?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "file".to_owned());
    let tmp = parent.join(format!(".{name}.tmp-{}", std::process::id()));
    let result = (|| {
        let mut f = fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = fs::remove_file(&tmp);
        return Err(DatasetError::Io {
            path: path.to_path_buf(),
            source: e,
        });
    }
    Ok(())
}

/// Reads a whole text file; a name ending in `.gz` is decompressed (gzip).
///
/// # Errors
/// [`DatasetError::MissingFile`], [`DatasetError::Io`], or [`DatasetError::Parse`] for
/// invalid UTF-8.
pub fn read_text(path: &Path) -> Result<String> {
    let bytes = fs::read(path).map_err(|e| DatasetError::io(path, e))?;
    let bytes = if path.extension().is_some_and(|e| e == "gz") {
        let mut out = Vec::with_capacity(bytes.len() * 4);
        flate2::read::MultiGzDecoder::new(&bytes[..])
            .read_to_end(&mut out)
            .map_err(|e| DatasetError::Io {
                path: path.to_path_buf(),
                source: e,
            })?;
        out
    } else {
        bytes
    };
    String::from_utf8(bytes).map_err(|e| {
        DatasetError::parse(
            path,
            0,
            format!("not UTF-8 text (byte {})", e.utf8_error().valid_up_to()),
        )
    })
}

/// Opens `path`, or `path` + `.gz` when only the compressed copy exists.
pub(crate) fn read_text_or_gz(path: &Path) -> Result<(String, std::path::PathBuf)> {
    if path.exists() {
        return Ok((read_text(path)?, path.to_path_buf()));
    }
    let mut gz = path.as_os_str().to_owned();
    gz.push(".gz");
    let gz = std::path::PathBuf::from(gz);
    if gz.exists() {
        return Ok((read_text(&gz)?, gz));
    }
    Err(DatasetError::MissingFile {
        path: path.to_path_buf(),
    })
}

/// Parses a finite `f64` field of a text file.
pub(crate) fn parse_f64(path: &Path, line: usize, field: &str, s: &str) -> Result<f64> {
    let v: f64 = s.trim().parse().map_err(|_| {
        DatasetError::parse(
            path,
            line,
            format!("field `{field}`: `{s}` is not a number"),
        )
    })?;
    if !v.is_finite() {
        return Err(DatasetError::non_finite(
            path,
            format!("line {line}"),
            field,
        ));
    }
    Ok(v)
}

/// Parses an unsigned integer field of a text file.
pub(crate) fn parse_usize(path: &Path, line: usize, field: &str, s: &str) -> Result<usize> {
    s.trim().parse().map_err(|_| {
        DatasetError::parse(
            path,
            line,
            format!("field `{field}`: `{s}` is not a non-negative integer"),
        )
    })
}

/// Checks that `v` is finite, naming the place if not.
pub(crate) fn check_finite(path: &Path, at: &str, field: &str, v: f64) -> Result<()> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(DatasetError::non_finite(path, at, field))
    }
}

/// Refuses a text file whose last line has no line end: it was cut (a writer that crashed
/// or a partial copy), and its last number may be silently shortened.
pub(crate) fn check_complete(path: &Path, text: &str) -> Result<()> {
    if !text.is_empty() && !text.ends_with('\n') {
        return Err(DatasetError::parse(
            path,
            text.lines().count(),
            "truncated file: the last line has no line end",
        ));
    }
    Ok(())
}
