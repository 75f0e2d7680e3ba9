//! `cps-fuzz`: the fuzz targets of the CPS readers and image pipeline, shared by the
//! libFuzzer binaries (`fuzz_targets/*.rs`, built by `cargo fuzz build`) and the stable
//! fallback driver (`src/main.rs`: seed export, replay, coverage-blind mutation loop).
//!
//! Every target is a plain `fn(&[u8])`: it must not panic on any input, and it asserts
//! invariants of what parsed (finite values, format → parse round trips, importer output
//! passes `validate`). A failed assertion is a crash like a panic inside a reader. See
//! `docs/fuzzing.md`.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::Read;
use std::path::{Path, PathBuf};

pub mod seeds;
pub mod targets;

/// The repository's `data/` directory (seeds come from there).
pub const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../data");

/// Separator of the files of a multi-file input (`mrclam`, `dataset_dir`).
pub const SECTION: &[u8] = b"\n=====\n";

/// Largest input the drivers feed (bytes); `run.sh` passes the same `-max_len`.
pub const MAX_INPUT: usize = 128 * 1024;

/// A target: one input, panics on a bug.
pub type Target = fn(&[u8]);

/// Every target by name.
pub const TARGETS: &[(&str, Target)] = &[
    ("carmen", targets::carmen),
    ("mrclam", targets::mrclam),
    ("dataset_manifest", targets::dataset_manifest),
    ("dataset_map", targets::dataset_map),
    ("dataset_trajectory", targets::dataset_trajectory),
    ("dataset_records", targets::dataset_records),
    ("dataset_dir", targets::dataset_dir),
    ("willson", targets::willson),
    ("image_edges", targets::image_edges),
    ("chessboard", targets::chessboard),
];

/// The target called `name`.
pub fn target(name: &str) -> Option<Target> {
    TARGETS.iter().find(|(n, _)| *n == name).map(|(_, f)| *f)
}

/// Splits a multi-file input at [`SECTION`].
pub fn split_sections(data: &[u8]) -> Vec<&[u8]> {
    let mut out = Vec::new();
    let mut rest = data;
    loop {
        match rest.windows(SECTION.len()).position(|w| w == SECTION) {
            Some(i) => {
                out.push(&rest[..i]);
                rest = &rest[i + SECTION.len()..];
            }
            None => {
                out.push(rest);
                return out;
            }
        }
    }
}

/// Joins files into a multi-file input (inverse of [`split_sections`]).
pub fn join_sections(parts: &[Vec<u8>]) -> Vec<u8> {
    let mut out = Vec::new();
    for (i, p) in parts.iter().enumerate() {
        if i > 0 {
            out.extend_from_slice(SECTION);
        }
        out.extend_from_slice(p);
    }
    out
}

/// A file's bytes, gunzipped when it starts with the gzip magic.
pub fn read_maybe_gz(path: &Path) -> Vec<u8> {
    let raw = std::fs::read(path).unwrap_or_default();
    if raw.starts_with(&[0x1f, 0x8b]) {
        let mut out = Vec::new();
        let _ = flate2::read::MultiGzDecoder::new(&raw[..]).read_to_end(&mut out);
        out
    } else {
        raw
    }
}

/// The first `n` lines of `bytes`.
pub fn head_lines(bytes: &[u8], n: usize) -> Vec<u8> {
    bytes
        .split_inclusive(|&b| b == b'\n')
        .take(n)
        .flatten()
        .copied()
        .collect()
}

/// A per-process scratch directory (in `/dev/shm` when there is one: the file-based
/// importers write their input there on every execution).
pub fn scratch(name: &str) -> PathBuf {
    let base = if Path::new("/dev/shm").is_dir() {
        PathBuf::from("/dev/shm")
    } else {
        std::env::temp_dir()
    };
    let d = base
        .join(format!("cps-fuzz-{}", std::process::id()))
        .join(name);
    let _ = std::fs::create_dir_all(&d);
    d
}

/// Removes this process's scratch directories.
pub fn clean_scratch() {
    if let Some(p) = scratch("x").parent() {
        let _ = std::fs::remove_dir_all(p);
    }
}
