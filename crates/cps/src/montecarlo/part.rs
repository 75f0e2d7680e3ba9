//! Partial results of a sharded study, and their exact merge.
//!
//! A shard (`cps montecarlo --shard K/N`) writes one file, `part-K-of-N.jsonl`, JSON lines:
//!
//! 1. a header ([`PartHeader`]): the format and its version, the program's version, the
//!    scenario's name and SHA-256, the whole study ([`StudySpec`]: runs, first seed,
//!    configurations with every option) and its SHA-256, the shard and its items;
//! 2. one line per item, in item order: `{"run": …}` with the seed and, per experiment, the
//!    per-step samples the statistics are made of (each `f64` as its IEEE-754 bits, so the
//!    values read back are the values computed, NaN included) or the experiment's error;
//! 3. a trailer `{"end": {"records": n, "sha256": …}}`, the SHA-256 of every byte before it.
//!
//! The file is written under a temporary name and renamed when complete, so a file with the
//! final name that passes its trailer check is a complete result: running the shard again
//! skips it (the study resumes where it stopped).
//!
//! [`merge`] checks the headers first (same program version, scenario and study; every
//! shard of `1…N` exactly once, unless partial), then streams the parts in shard order,
//! checking each record's item number and each file's trailer, into the same
//! [`StudyFold`] the unsharded study uses. The runs are therefore folded in the same order
//! with the same values, and the report is byte-identical to the unsharded one whatever the
//! sharding and the thread count. Memory: one record at a time.

use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::accumulate::{Outcome, StepSample};
use super::study::{RunRecord, Shard, StudyFold, StudySpec, execute};
use super::{MonteCarloError, MonteCarloReport, PartialNote};
use crate::eval::Innovation;

/// The `format` field of a part's header.
pub const PART_FORMAT: &str = "cps-montecarlo-part";
/// The version of the part format this program writes and reads.
pub const PART_FORMAT_VERSION: u32 = 1;

/// Why a partial result cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum PartError {
    /// Reading, writing or listing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A line is not what the format says.
    #[error("{path}, line {line}: damaged part ({source})")]
    Json {
        /// The file.
        path: PathBuf,
        /// Line number (1-based).
        line: usize,
        /// The parser's error.
        source: serde_json::Error,
    },
    /// The file is damaged or incomplete.
    #[error("{path}, line {line}: damaged part: {what}")]
    Damaged {
        /// The file.
        path: PathBuf,
        /// Line number (1-based).
        line: usize,
        /// What is wrong.
        what: String,
    },
    /// Two parts do not belong to the same study.
    #[error("{path}: not the same study as {other}: {what} differ")]
    Mismatch {
        /// The part refused.
        path: PathBuf,
        /// The part it was compared with.
        other: PathBuf,
        /// What differs (program version, scenario, options, number of shards).
        what: &'static str,
    },
    /// A shard's result already exists for another study.
    #[error("{path} holds a part of another study ({what} differ); remove it or use another --out")]
    OtherStudy {
        /// The existing file.
        path: PathBuf,
        /// What differs.
        what: &'static str,
    },
    /// The same shard is given twice.
    #[error("shard {shard} is given twice: {a} and {b}")]
    Duplicate {
        /// The shard.
        shard: Shard,
        /// One file.
        a: PathBuf,
        /// The other.
        b: PathBuf,
    },
    /// Not every shard is there.
    #[error(
        "incomplete study: shard(s) {missing} of {count} missing (merge them too, or use --partial)"
    )]
    Incomplete {
        /// The missing shards, comma-separated.
        missing: String,
        /// The number of shards.
        count: usize,
    },
    /// No part file was given or found.
    #[error("no part file (part-K-of-N.jsonl) in {0}")]
    NoParts(String),
}

/// The first line of a part.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PartHeader {
    /// [`PART_FORMAT`].
    pub format: String,
    /// [`PART_FORMAT_VERSION`].
    pub format_version: u32,
    /// The program that wrote it: `cps VERSION`.
    pub program: String,
    /// The scenario's name.
    pub scenario: String,
    /// SHA-256 (hex) of the scenario (its JSON form, every field).
    pub scenario_sha256: String,
    /// SHA-256 (hex) of the study's JSON form.
    pub study_sha256: String,
    /// The whole study.
    pub study: StudySpec,
    /// This part.
    pub shard: Shard,
    /// The items `[start, end)` it holds.
    pub items: (usize, usize),
}

/// The program's version as written in parts.
pub fn program_version() -> String {
    format!("cps {}", env!("CARGO_PKG_VERSION"))
}

fn sha256_hex(bytes: &[u8]) -> String {
    format!("{:x}", Sha256::digest(bytes))
}

/// SHA-256 (hex) of a scenario's JSON form.
pub fn scenario_sha256(scenario: &cps_sim::Scenario) -> String {
    sha256_hex(
        serde_json::to_string(scenario)
            .unwrap_or_default()
            .as_bytes(),
    )
}

/// SHA-256 (hex) of a study's JSON form.
pub fn study_sha256(study: &StudySpec) -> String {
    sha256_hex(serde_json::to_string(study).unwrap_or_default().as_bytes())
}

impl PartHeader {
    /// The header of shard `shard` of `study` on `scenario`, written by this program.
    pub fn new(scenario: &cps_sim::Scenario, study: &StudySpec, shard: Shard) -> Self {
        Self {
            format: PART_FORMAT.into(),
            format_version: PART_FORMAT_VERSION,
            program: program_version(),
            scenario: scenario.name.clone(),
            scenario_sha256: scenario_sha256(scenario),
            study_sha256: study_sha256(study),
            study: study.clone(),
            shard,
            items: shard.range(study.items()),
        }
    }

    /// What differs between the studies of two headers (`None`: the same study).
    fn difference(&self, other: &PartHeader) -> Option<&'static str> {
        if self.program != other.program {
            Some("program versions")
        } else if self.scenario_sha256 != other.scenario_sha256 {
            Some("scenarios")
        } else if self.study_sha256 != other.study_sha256 {
            Some("study options (runs, seeds, experiments' options or sweep)")
        } else if self.shard.count != other.shard.count {
            Some("numbers of shards")
        } else {
            None
        }
    }
}

/// An `f64` as its bits (exact, NaN included).
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
struct Bits(u64);

impl From<f64> for Bits {
    fn from(v: f64) -> Self {
        Bits(v.to_bits())
    }
}

impl From<Bits> for f64 {
    fn from(b: Bits) -> Self {
        f64::from_bits(b.0)
    }
}

/// A step sample on the wire: step, NEES, `e_pos`, `s_pos`, `e_hdg`, `s_hdg`, (NIS, dof).
#[derive(Debug, Clone, Serialize, Deserialize)]
struct WireStep(
    usize,
    Option<Bits>,
    Bits,
    Bits,
    Bits,
    Bits,
    Option<(Bits, usize)>,
);

#[derive(Debug, Clone, Serialize, Deserialize)]
enum WireOutcome {
    #[serde(rename = "steps")]
    Steps(Vec<WireStep>),
    #[serde(rename = "failed")]
    Failed(String),
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct WireRecord {
    item: usize,
    seed: u64,
    laser: WireOutcome,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    monocular: Option<WireOutcome>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct Trailer {
    records: usize,
    sha256: String,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
enum Line {
    #[serde(rename = "run")]
    Run(WireRecord),
    #[serde(rename = "end")]
    End(Trailer),
}

fn to_wire(o: &Outcome) -> WireOutcome {
    match o {
        Ok(steps) => WireOutcome::Steps(
            steps
                .iter()
                .map(|s| {
                    WireStep(
                        s.step,
                        s.nees.map(Bits::from),
                        s.e_pos.into(),
                        s.s_pos.into(),
                        s.e_hdg.into(),
                        s.s_hdg.into(),
                        s.innovation.map(|i| (i.nis.into(), i.dof)),
                    )
                })
                .collect(),
        ),
        Err(m) => WireOutcome::Failed(m.clone()),
    }
}

fn from_wire(o: WireOutcome) -> Outcome {
    match o {
        WireOutcome::Steps(steps) => Ok(steps
            .into_iter()
            .map(
                |WireStep(step, nees, e_pos, s_pos, e_hdg, s_hdg, innovation)| StepSample {
                    step,
                    nees: nees.map(f64::from),
                    e_pos: e_pos.into(),
                    s_pos: s_pos.into(),
                    e_hdg: e_hdg.into(),
                    s_hdg: s_hdg.into(),
                    innovation: innovation.map(|(nis, dof)| Innovation {
                        nis: nis.into(),
                        dof,
                    }),
                },
            )
            .collect()),
        WireOutcome::Failed(m) => Err(m),
    }
}

/// The file name of shard `shard`: `part-K-of-N.jsonl`, K zero-padded to N's width.
pub fn part_file_name(shard: Shard) -> String {
    let w = shard.count.to_string().len();
    format!("part-{:0w$}-of-{}.jsonl", shard.index, shard.count)
}

/// What [`run_shard`] did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ShardOutcome {
    /// The part was computed and written (`replaced`: over a damaged file of that name).
    Written {
        /// The part file.
        path: PathBuf,
        /// Whether a damaged file was replaced.
        replaced: bool,
    },
    /// A complete part of the same study was there already: nothing was run.
    Skipped(PathBuf),
}

/// Runs shard `shard` of `study` on `scenario` and writes its part into `dir` (see the
/// module docs), calling `progress` after each run; skips it if its complete part exists.
///
/// # Errors
/// [`PartError::OtherStudy`] if `dir` holds a complete part of another study under this
/// shard's name; [`PartError::Io`] if it cannot be written; a failed simulation.
pub fn run_shard(
    scenario: &cps_sim::Scenario,
    study: &StudySpec,
    shard: Shard,
    dir: &Path,
    progress: &(dyn Fn() + Sync),
) -> Result<ShardOutcome, MonteCarloError> {
    study.validate()?;
    let header = PartHeader::new(scenario, study, shard);
    let path = dir.join(part_file_name(shard));
    let mut replaced = false;
    if path.exists() {
        match verify(&path) {
            Ok(existing) => {
                if let Some(what) = existing
                    .difference(&header)
                    .or((existing.shard != shard).then_some("shards"))
                {
                    return Err(PartError::OtherStudy { path, what }.into());
                }
                return Ok(ShardOutcome::Skipped(path));
            }
            Err(_) => replaced = true,
        }
    }
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| PartError::Io { path, source }
    };
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let tmp = dir.join(format!(
        ".{}.tmp-{}",
        part_file_name(shard),
        std::process::id()
    ));
    let result = (|| -> Result<(), MonteCarloError> {
        let file = std::fs::File::create(&tmp).map_err(io(&tmp))?;
        let mut w = HashingWriter {
            inner: BufWriter::new(file),
            hash: Sha256::new(),
        };
        let json = |e: serde_json::Error| PartError::Json {
            path: tmp.clone(),
            line: 0,
            source: e,
        };
        serde_json::to_writer(&mut w, &header).map_err(json)?;
        w.write_all(b"\n").map_err(io(&tmp))?;
        let mut records = 0usize;
        execute(scenario, study, header.items, progress, |r| {
            let line = Line::Run(WireRecord {
                item: r.item,
                seed: r.seed,
                laser: to_wire(&r.laser),
                monocular: r.monocular.as_ref().map(to_wire),
            });
            serde_json::to_writer(&mut w, &line).map_err(json)?;
            w.write_all(b"\n").map_err(io(&tmp))?;
            records += 1;
            Ok(())
        })?;
        let trailer = Line::End(Trailer {
            records,
            sha256: format!("{:x}", w.hash.clone().finalize()),
        });
        let mut inner = w.inner;
        serde_json::to_writer(&mut inner, &trailer).map_err(json)?;
        inner.write_all(b"\n").map_err(io(&tmp))?;
        let file = inner.into_inner().map_err(|e| PartError::Io {
            path: tmp.clone(),
            source: e.into_error(),
        })?;
        file.sync_all().map_err(io(&tmp))?;
        std::fs::rename(&tmp, &path).map_err(io(&path))?;
        Ok(())
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.map(|()| ShardOutcome::Written { path, replaced })
}

/// A writer that hashes what it writes.
struct HashingWriter<W: Write> {
    inner: W,
    hash: Sha256,
}

impl<W: Write> Write for HashingWriter<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.hash.update(&buf[..n]);
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

/// Reads a part's header (its first line only).
///
/// # Errors
/// [`PartError`] naming the file.
pub fn read_header(path: &Path) -> Result<PartHeader, PartError> {
    let file = std::fs::File::open(path).map_err(|source| PartError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut r = BufReader::new(file);
    let mut line = Vec::new();
    read_line(&mut r, &mut line, path, 1)?;
    parse_header(&line, path)
}

/// Reads one line (at most 1 GiB) into `buf`; a missing end of line is damage.
fn read_line<R: BufRead>(
    r: &mut R,
    buf: &mut Vec<u8>,
    path: &Path,
    line: usize,
) -> Result<bool, PartError> {
    buf.clear();
    let n = std::io::Read::take(&mut *r, 1 << 30)
        .read_until(b'\n', buf)
        .map_err(|source| PartError::Io {
            path: path.to_path_buf(),
            source,
        })?;
    if n == 0 {
        return Ok(false);
    }
    if buf.last() != Some(&b'\n') {
        return Err(PartError::Damaged {
            path: path.to_path_buf(),
            line,
            what: "the file ends in the middle of a line (truncated)".into(),
        });
    }
    Ok(true)
}

fn parse_header(line: &[u8], path: &Path) -> Result<PartHeader, PartError> {
    let h: PartHeader = serde_json::from_slice(line).map_err(|source| PartError::Json {
        path: path.to_path_buf(),
        line: 1,
        source,
    })?;
    let damaged = |what: String| PartError::Damaged {
        path: path.to_path_buf(),
        line: 1,
        what,
    };
    if h.format != PART_FORMAT {
        return Err(damaged(format!(
            "format {:?}, expected {PART_FORMAT:?}",
            h.format
        )));
    }
    if h.format_version != PART_FORMAT_VERSION {
        return Err(damaged(format!(
            "format version {}, this program reads {PART_FORMAT_VERSION}",
            h.format_version
        )));
    }
    if h.study.validate().is_err()
        || h.shard.index == 0
        || h.shard.index > h.shard.count
        || h.items != h.shard.range(h.study.items())
        || study_sha256(&h.study) != h.study_sha256
    {
        return Err(damaged(
            "the header's study, shard and items do not agree".into(),
        ));
    }
    Ok(h)
}

/// Reads a whole part, checking every line and the trailer, and hands its records to `f`
/// in order; returns the header.
fn stream(
    path: &Path,
    mut f: impl FnMut(RunRecord) -> Result<(), MonteCarloError>,
) -> Result<PartHeader, MonteCarloError> {
    let file = std::fs::File::open(path).map_err(|source| PartError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut r = BufReader::new(file);
    let mut buf = Vec::new();
    let mut hash = Sha256::new();
    if !read_line(&mut r, &mut buf, path, 1)? {
        return Err(PartError::Damaged {
            path: path.to_path_buf(),
            line: 1,
            what: "empty file".into(),
        }
        .into());
    }
    let header = parse_header(&buf, path)?;
    hash.update(&buf);
    let damaged = |line: usize, what: String| PartError::Damaged {
        path: path.to_path_buf(),
        line,
        what,
    };
    let mut next = header.items.0;
    let mut line_no = 1;
    loop {
        line_no += 1;
        if !read_line(&mut r, &mut buf, path, line_no)? {
            return Err(damaged(line_no, "no trailer: the part is incomplete".into()).into());
        }
        let line: Line = serde_json::from_slice(&buf).map_err(|source| PartError::Json {
            path: path.to_path_buf(),
            line: line_no,
            source,
        })?;
        match line {
            Line::Run(w) => {
                hash.update(&buf);
                if w.item != next || next >= header.items.1 {
                    return Err(
                        damaged(line_no, format!("item {}, expected {next}", w.item)).into(),
                    );
                }
                if w.seed != header.study.item(w.item).1
                    || w.monocular.is_some() == header.study.laser_only
                {
                    return Err(damaged(
                        line_no,
                        format!(
                            "item {} does not match the study's seeds or experiments",
                            w.item
                        ),
                    )
                    .into());
                }
                next += 1;
                f(RunRecord {
                    item: w.item,
                    seed: w.seed,
                    laser: from_wire(w.laser),
                    monocular: w.monocular.map(from_wire),
                })?;
            }
            Line::End(t) => {
                if t.records != next - header.items.0 || next != header.items.1 {
                    return Err(damaged(
                        line_no,
                        format!(
                            "{} records, the shard has {}",
                            next - header.items.0,
                            header.items.1 - header.items.0
                        ),
                    )
                    .into());
                }
                if t.sha256 != format!("{:x}", hash.finalize()) {
                    return Err(damaged(line_no, "checksum mismatch".into()).into());
                }
                line_no += 1;
                if read_line(&mut r, &mut buf, path, line_no)? {
                    return Err(damaged(line_no, "data after the trailer".into()).into());
                }
                return Ok(header);
            }
        }
    }
}

/// Checks a whole part (every line, the trailer's count and checksum); returns its header.
///
/// # Errors
/// [`PartError`] naming the file and line.
pub fn verify(path: &Path) -> Result<PartHeader, MonteCarloError> {
    stream(path, |_| Ok(()))
}

/// The part files named by `args`: files as given, directories replaced by the
/// `part-*-of-*.jsonl` files they hold (sorted by name).
///
/// # Errors
/// [`PartError::Io`] for a directory that cannot be listed, [`PartError::NoParts`] if none.
pub fn part_files(args: &[PathBuf]) -> Result<Vec<PathBuf>, PartError> {
    let mut out = Vec::new();
    for a in args {
        if a.is_dir() {
            let io = |source| PartError::Io {
                path: a.clone(),
                source,
            };
            let mut v: Vec<PathBuf> = std::fs::read_dir(a)
                .map_err(io)?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| {
                    p.file_name()
                        .and_then(|n| n.to_str())
                        .is_some_and(|n| n.starts_with("part-") && n.ends_with(".jsonl"))
                })
                .collect();
            v.sort();
            out.extend(v);
        } else {
            out.push(a.clone());
        }
    }
    if out.is_empty() {
        let names: Vec<String> = args.iter().map(|p| p.display().to_string()).collect();
        return Err(PartError::NoParts(names.join(", ")));
    }
    Ok(out)
}

/// The result of [`merge`]: the study and one report per configuration with runs.
#[derive(Debug, Clone)]
pub struct Merged {
    /// The study (from the parts' headers).
    pub study: StudySpec,
    /// Reports by configuration index (all configurations unless partial).
    pub reports: std::collections::BTreeMap<usize, MonteCarloReport>,
    /// Whether some shards are missing.
    pub partial: bool,
}

/// Merges parts (see the module docs). With `partial`, missing shards are allowed and every
/// report says which shards and seeds it holds.
///
/// # Errors
/// [`PartError`] (through [`MonteCarloError::Part`]) for a damaged part, parts of different
/// studies, a shard given twice, or (without `partial`) a missing shard.
pub fn merge(paths: &[PathBuf], partial: bool) -> Result<Merged, MonteCarloError> {
    if paths.is_empty() {
        return Err(PartError::NoParts("the arguments".into()).into());
    }
    let mut headers: Vec<(PartHeader, &PathBuf)> = paths
        .iter()
        .map(|p| read_header(p).map(|h| (h, p)))
        .collect::<Result<_, _>>()?;
    headers.sort_by_key(|(h, _)| h.shard.index);
    let (first, first_path) = (&headers[0].0, headers[0].1);
    for (h, p) in &headers[1..] {
        if let Some(what) = h.difference(first) {
            return Err(PartError::Mismatch {
                path: (*p).clone(),
                other: first_path.clone(),
                what,
            }
            .into());
        }
    }
    for w in headers.windows(2) {
        if w[0].0.shard == w[1].0.shard {
            return Err(PartError::Duplicate {
                shard: w[0].0.shard,
                a: w[0].1.clone(),
                b: w[1].1.clone(),
            }
            .into());
        }
    }
    let count = first.shard.count;
    let present: Vec<usize> = headers.iter().map(|(h, _)| h.shard.index).collect();
    let missing: Vec<String> = (1..=count)
        .filter(|k| !present.contains(k))
        .map(|k| k.to_string())
        .collect();
    if !missing.is_empty() && !partial {
        return Err(PartError::Incomplete {
            missing: missing.join(", "),
            count,
        }
        .into());
    }
    let study = first.study.clone();
    let scenario = first.scenario.clone();
    let mut fold = StudyFold::new(&study, &scenario);
    // Seeds merged per configuration, as inclusive ranges.
    let mut seeds: std::collections::BTreeMap<usize, Vec<(u64, u64)>> = Default::default();
    for (h, p) in &headers {
        let got = stream(p, |r| {
            let (c, seed) = study.item(r.item);
            let v = seeds.entry(c).or_default();
            match v.last_mut() {
                Some(last) if last.1.wrapping_add(1) == seed => last.1 = seed,
                _ => v.push((seed, seed)),
            }
            fold.push(&r)
        })?;
        if got.study_sha256 != h.study_sha256 {
            return Err(PartError::Damaged {
                path: (*p).clone(),
                line: 1,
                what: "the header changed while merging".into(),
            }
            .into());
        }
    }
    let mut reports = fold.finish();
    let is_partial = !missing.is_empty();
    if is_partial {
        for (c, r) in &mut reports {
            r.partial = Some(PartialNote {
                shards_merged: present.clone(),
                shards: count,
                runs_planned: study.runs,
                seeds: seeds.remove(c).unwrap_or_default(),
            });
        }
    }
    Ok(Merged {
        study,
        reports,
        partial: is_partial,
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn records_round_trip_exactly() {
        let steps: Vec<StepSample> = [0.1, f64::NAN, 1e-300, 3.0e12, -0.0]
            .iter()
            .enumerate()
            .map(|(k, &v)| StepSample {
                step: k,
                nees: (k % 2 == 0).then_some(v * 3.7),
                e_pos: v,
                s_pos: v / 7.0,
                e_hdg: 1.0 / 3.0,
                s_hdg: f64::INFINITY,
                innovation: (k != 1).then_some(Innovation { nis: v, dof: k }),
            })
            .collect();
        for o in [Ok(steps), Err("step 7: did not converge".to_string())] {
            let line = serde_json::to_string(&to_wire(&o)).unwrap();
            let back = from_wire(serde_json::from_str(&line).unwrap());
            match (&o, &back) {
                (Ok(a), Ok(b)) => {
                    assert_eq!(a.len(), b.len());
                    for (x, y) in a.iter().zip(b) {
                        let bits = |s: &StepSample| {
                            (
                                s.step,
                                s.nees.map(f64::to_bits),
                                s.e_pos.to_bits(),
                                s.s_pos.to_bits(),
                                s.e_hdg.to_bits(),
                                s.s_hdg.to_bits(),
                                s.innovation.map(|i| (i.nis.to_bits(), i.dof)),
                            )
                        };
                        assert_eq!(bits(x), bits(y));
                    }
                }
                (Err(a), Err(b)) => assert_eq!(a, b),
                _ => panic!("{line}"),
            }
        }
    }

    #[test]
    fn part_names_sort_in_shard_order() {
        let names: Vec<String> = (1..=12)
            .map(|index| part_file_name(Shard { index, count: 12 }))
            .collect();
        assert_eq!(names[0], "part-01-of-12.jsonl");
        let mut sorted = names.clone();
        sorted.sort();
        assert_eq!(sorted, names);
    }
}
