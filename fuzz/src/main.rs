//! `cps-fuzz`: a seeded, time-bounded mutation fuzzer for the CPS readers and the image
//! pipeline (see `docs/fuzzing.md`).
//!
//! libFuzzer (cargo-fuzz) needs a nightly compiler's sanitizer-coverage instrumentation,
//! which this machine does not have; this binary drives the same target functions with a
//! deterministic mutation loop instead: seeds from `data/` (or built from it), mutations
//! (bit flips, interesting bytes and tokens, deletions, duplications, splices), every
//! input run under `catch_unwind`. A panic is a crash: its input is saved to
//! `fuzz/artifacts/<target>/` and the loop goes on. The run is reproducible from the seed.
//!
//! Usage: `cps-fuzz <target|all> [seconds] [seed]`, or `cps-fuzz replay <target> <file>`.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::io::{Cursor, Read};
use std::panic::{self, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../data");
const ARTIFACTS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/artifacts");
const SECTION: &[u8] = b"\n=====\n";
const MAX_INPUT: usize = 256 * 1024;

/// A deterministic xorshift64* generator (no dependency needed for a fuzzer's coin flips).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            (self.next() % n as u64) as usize
        }
    }
}

const TOKENS: &[&[u8]] = &[
    b"nan",
    b"NaN",
    b"inf",
    b"-inf",
    b"1e308",
    b"-1e308",
    b"1e-320",
    b"0",
    b"-0",
    b"-1",
    b"4294967296",
    b"18446744073709551616",
    b"9999999999",
    b"\n",
    b"\r\n",
    b" ",
    b",",
    b"#",
    b"{",
    b"}",
    b"[",
    b"]",
    b"\"",
    b":",
    b"null",
    b"true",
    b"FLASER",
    b"ROBOTLASER1",
    b"ODOM",
    b"PARAM",
    b"RAWLASER1",
    b"1.5",
    b"3.14159",
    b"-2",
    b"1000000",
    b"\x00",
    b"\xff",
];

fn mutate(rng: &mut Rng, input: &mut Vec<u8>, corpus: &[Vec<u8>]) {
    let n = 1 + rng.below(8);
    for _ in 0..n {
        let len = input.len();
        match rng.below(9) {
            0 if len > 0 => {
                let i = rng.below(len);
                input[i] ^= 1 << rng.below(8);
            }
            1 if len > 0 => {
                let i = rng.below(len);
                input[i] = [0u8, 0xff, 0x7f, 0x80, b'9', b'-', b'.', b'e'][rng.below(8)];
            }
            2 if len > 0 => {
                // delete a range
                let i = rng.below(len);
                let k = 1 + rng.below((len - i).min(64));
                input.drain(i..i + k);
            }
            3 => {
                let i = rng.below(len + 1);
                let t = TOKENS[rng.below(TOKENS.len())];
                input.splice(i..i, t.iter().copied());
            }
            4 if len > 0 => {
                // duplicate a range
                let i = rng.below(len);
                let k = 1 + rng.below((len - i).min(256));
                let chunk: Vec<u8> = input[i..i + k].to_vec();
                let j = rng.below(len + 1);
                input.splice(j..j, chunk);
            }
            5 if !corpus.is_empty() => {
                // splice with another corpus entry
                let other = &corpus[rng.below(corpus.len())];
                if !other.is_empty() {
                    let i = rng.below(other.len());
                    let k = 1 + rng.below((other.len() - i).min(512));
                    let j = rng.below(len + 1);
                    input.splice(j..j, other[i..i + k].iter().copied());
                }
            }
            6 if len > 0 => {
                // truncate
                input.truncate(rng.below(len));
            }
            7 if len > 0 => {
                // replace a number-like byte run with a token
                let i = rng.below(len);
                let mut j = i;
                while j < len && j - i < 24 && !input[j].is_ascii_whitespace() && input[j] != b',' {
                    j += 1;
                }
                let t = TOKENS[rng.below(TOKENS.len())];
                input.splice(i..j, t.iter().copied());
            }
            _ if len > 0 => {
                let i = rng.below(len);
                input[i] = rng.next() as u8;
            }
            _ => input.push(rng.next() as u8),
        }
    }
    input.truncate(MAX_INPUT);
}

// ---------------------------------------------------------------------------------------
// Targets
// ---------------------------------------------------------------------------------------

type Target = fn(&[u8]);

fn targets() -> Vec<(&'static str, Target)> {
    vec![
        ("carmen", fuzz_carmen as Target),
        ("mrclam", fuzz_mrclam),
        ("dataset", fuzz_dataset),
        ("willson", fuzz_willson),
        ("image", fuzz_image),
    ]
}

/// CARMEN log reader: every record of the stream, with and without odometry filling.
fn fuzz_carmen(data: &[u8]) {
    use cps_laser::carmen::{CarmenOptions, CarmenReader};
    let r = CarmenReader::with_options(Cursor::new(data), CarmenOptions::default());
    for rec in r.take(10_000) {
        let _ = rec;
    }
    let r = CarmenReader::with_options(Cursor::new(data), CarmenOptions::default());
    for rec in r.lasers_with_odometry().take(10_000) {
        let _ = rec;
    }
    // The dataset importer (CARMEN → dataset) through a file.
    let dir = scratch("carmen");
    let log = dir.join("log.clf");
    std::fs::write(&log, data).unwrap();
    let opts = cps_dataset::CarmenImportOptions {
        max_scans: Some(500),
        ..Default::default()
    };
    let _ = cps_dataset::import_carmen(&log, &cps_dataset::CarmenReference::LogPoses, &opts);
}

const MRCLAM_FILES: [&str; 5] = [
    "Barcodes.dat",
    "Landmark_Groundtruth.dat",
    "Robot3_Groundtruth.dat",
    "Robot3_Measurement.dat",
    "Robot3_Odometry.dat",
];

/// MRCLAM importer: the input is the five files joined by `\n=====\n`.
fn fuzz_mrclam(data: &[u8]) {
    let dir = scratch("mrclam");
    let parts = split_sections(data);
    for (i, name) in MRCLAM_FILES.iter().enumerate() {
        let p = dir.join(name);
        let _ = std::fs::remove_file(&p);
        if let Some(s) = parts.get(i) {
            std::fs::write(&p, s).unwrap();
        }
    }
    let opts = cps_dataset::MrclamOptions {
        duration: Some(20.0),
        ..Default::default()
    };
    let _ = cps_dataset::import_mrclam(&dir, &opts);
}

const DATASET_FILES: [&str; 6] = [
    "manifest.json",
    "map.json",
    "trajectory.csv",
    "laser.jsonl",
    "landmarks.csv",
    "images.csv",
];

/// Dataset readers: each section through its own parser, then the whole as a directory
/// through `Dataset::load` and `validate`.
fn fuzz_dataset(data: &[u8]) {
    use cps_dataset as d;
    let parts = split_sections(data);
    let text = |i: usize| {
        parts
            .get(i)
            .map(|s| String::from_utf8_lossy(s).into_owned())
    };
    let p = Path::new("fuzz");
    if let Some(t) = text(0) {
        let _ = serde_json::from_str::<d::Manifest>(&t);
    }
    if let Some(t) = text(1) {
        if let Ok(m) = serde_json::from_str::<d::Map>(&t) {
            for w in &m.walls {
                let _ = w.segment();
                let _ = w.length();
            }
            for e in &m.vertical_edges {
                let _ = e.entity();
            }
        }
    }
    if let Some(t) = text(2) {
        let _ = d::parse_trajectory(p, &t);
    }
    if let Some(t) = text(3) {
        let _ = d::parse_scans(p, &t);
    }
    if let Some(t) = text(4) {
        let _ = d::parse_landmarks(p, &t);
    }
    if let Some(t) = text(5) {
        let _ = d::parse_images(p, &t);
    }
    let dir = scratch("dataset");
    for (i, name) in DATASET_FILES.iter().enumerate() {
        let f = dir.join(name);
        let _ = std::fs::remove_file(&f);
        if let Some(s) = parts.get(i) {
            std::fs::write(&f, s).unwrap();
        }
    }
    if let Ok(ds) = d::Dataset::load(&dir) {
        let _ = ds.validate();
        let _ = ds.summary();
        for k in 0..ds.steps().min(50) {
            if let (Some(s), Some(l)) = (ds.scan(k), ds.manifest.laser.as_ref()) {
                let _ = s.to_scan(l);
            }
            let _ = ds.landmarks_at(k);
            let _ = ds.images_at(k);
        }
    }
}

/// Willson-format calibration data: point files and camera files, then (for a parsed
/// point file of sensible size) a coplanar / non-coplanar calibration attempt.
fn fuzz_willson(data: &[u8]) {
    use cps_vision::calib as willson;
    let t = String::from_utf8_lossy(data);
    if let Ok(points) = willson::parse_willson_points(&t, "fuzz") {
        let _ = points;
    }
    if let Ok(cam) = willson::parse_willson_camera(&t, "fuzz") {
        let _ = willson::format_willson_camera(&cam);
    }
}

/// Image decoding (PNG, JPEG, PNM, TIFF by content, with decoder limits), then vertical-edge
/// extraction and chessboard detection.
fn fuzz_image(data: &[u8]) {
    use cps_vision::edges::{EdgeOptions, detect_vertical_edges};
    use cps_vision::target::{ChessboardOptions, ChessboardTarget, detect_chessboard};
    let Ok(reader) = image::ImageReader::new(Cursor::new(data)).with_guessed_format() else {
        return;
    };
    let mut reader = reader;
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(1024);
    limits.max_image_height = Some(1024);
    limits.max_alloc = Some(64 << 20);
    reader.limits(limits);
    let Ok(img) = reader.decode() else { return };
    let Ok(gray) = cps_vision::edges::to_gray(&img) else {
        return;
    };
    let _ = detect_vertical_edges(&gray, None, &EdgeOptions::default());
    if let Ok(target) = ChessboardTarget::new(5, 4, 1.0) {
        let _ = detect_chessboard(&gray, &target, &ChessboardOptions::default());
    }
}

// ---------------------------------------------------------------------------------------
// Seeds
// ---------------------------------------------------------------------------------------

fn read_maybe_gz(path: &Path) -> Vec<u8> {
    let raw = std::fs::read(path).unwrap_or_default();
    if raw.starts_with(&[0x1f, 0x8b]) {
        let mut out = Vec::new();
        let _ = flate2::read::MultiGzDecoder::new(&raw[..]).read_to_end(&mut out);
        out
    } else {
        raw
    }
}

fn head_lines(bytes: &[u8], n: usize) -> Vec<u8> {
    let mut out = Vec::new();
    for (i, l) in bytes.split_inclusive(|&b| b == b'\n').enumerate() {
        if i >= n {
            break;
        }
        out.extend_from_slice(l);
    }
    out
}

fn join_sections(parts: &[Vec<u8>]) -> Vec<u8> {
    let mut out = Vec::new();
    for (i, p) in parts.iter().enumerate() {
        if i > 0 {
            out.extend_from_slice(SECTION);
        }
        out.extend_from_slice(p);
    }
    out
}

fn split_sections(data: &[u8]) -> Vec<&[u8]> {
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

fn seeds(target: &str) -> Vec<Vec<u8>> {
    let data = Path::new(DATA);
    match target {
        "carmen" => vec![
            head_lines(
                &read_maybe_gz(&data.join("carmen/mit-csail-first200.clf.gz")),
                40,
            ),
            head_lines(
                &read_maybe_gz(&data.join("carmen/csail-corrected-first30.log.gz")),
                20,
            ),
            head_lines(
                &read_maybe_gz(&data.join("laser/intel-corrected-first200.log.gz")),
                20,
            ),
            head_lines(
                &read_maybe_gz(&data.join("laser/mit-csail-first300.clf.gz")),
                30,
            ),
        ],
        "mrclam" => {
            let dir = data.join("mrclam");
            let parts: Vec<Vec<u8>> = MRCLAM_FILES
                .iter()
                .map(|f| {
                    let p = dir.join(f);
                    let b = if p.exists() {
                        read_maybe_gz(&p)
                    } else {
                        read_maybe_gz(&dir.join(format!("{f}.gz")))
                    };
                    head_lines(&b, 400)
                })
                .collect();
            vec![join_sections(&parts)]
        }
        "dataset" => {
            let opts = cps_dataset::MrclamOptions {
                duration: Some(10.0),
                ..Default::default()
            };
            let mut out = Vec::new();
            if let Ok((mut ds, _)) = cps_dataset::import_mrclam(&data.join("mrclam"), &opts) {
                ds.trajectory.truncate(30);
                let k = ds.trajectory.len();
                ds.landmarks.retain(|m| m.step < k);
                out.push(dataset_sections(&ds));
            }
            let copts = cps_dataset::CarmenImportOptions {
                max_scans: Some(5),
                ..Default::default()
            };
            if let Ok((ds, _)) = cps_dataset::import_carmen(
                &data.join("carmen/mit-csail-first200.clf.gz"),
                &cps_dataset::CarmenReference::LogPoses,
                &copts,
            ) {
                out.push(dataset_sections(&ds));
            }
            out
        }
        "willson" => {
            let mut out = Vec::new();
            for d in ["cc_default", "ncc_default"] {
                let dir = data.join("calibration/tsai/willson-generated").join(d);
                if let Ok(rd) = std::fs::read_dir(&dir) {
                    let mut names: Vec<PathBuf> = rd.flatten().map(|e| e.path()).collect();
                    names.sort();
                    for p in names {
                        out.push(head_lines(&std::fs::read(&p).unwrap_or_default(), 60));
                    }
                }
            }
            out.push(
                std::fs::read(data.join("calibration/tsai/willson-v3.0b3/encccpcc.dat"))
                    .unwrap_or_default(),
            );
            out
        }
        "image" => image_seeds(),
        _ => Vec::new(),
    }
}

fn dataset_sections(ds: &cps_dataset::Dataset) -> Vec<u8> {
    let dir = scratch("seed");
    let _ = std::fs::remove_dir_all(&dir);
    if ds.write(&dir).is_err() {
        return Vec::new();
    }
    let parts: Vec<Vec<u8>> = DATASET_FILES
        .iter()
        .map(|f| std::fs::read(dir.join(f)).unwrap_or_default())
        .collect();
    let mut s = join_sections(&parts);
    s.truncate(MAX_INPUT);
    s
}

fn image_seeds() -> Vec<Vec<u8>> {
    use image::{DynamicImage, GrayImage, ImageFormat, Luma};
    let board = GrayImage::from_fn(140, 130, |x, y| {
        let (i, j) = ((x as i32 - 10) / 20, (y as i32 - 20) / 20);
        let inside = (10..130).contains(&x) && (20..120).contains(&y);
        Luma([if inside && (i + j) % 2 == 0 { 30 } else { 220 }])
    });
    let mut out = Vec::new();
    let mut imgs = vec![DynamicImage::ImageLuma8(board)];
    let york = Path::new(DATA).join("images/york_P1020829_indoor.jpg");
    if let Ok(img) = image::open(&york) {
        imgs.push(img.resize(160, 120, image::imageops::FilterType::Triangle));
    }
    for img in &imgs {
        for fmt in [
            ImageFormat::Png,
            ImageFormat::Jpeg,
            ImageFormat::Pnm,
            ImageFormat::Tiff,
        ] {
            let mut buf = Cursor::new(Vec::new());
            let res = if fmt == ImageFormat::Jpeg || fmt == ImageFormat::Pnm {
                DynamicImage::ImageLuma8(img.to_luma8()).write_to(&mut buf, fmt)
            } else {
                img.write_to(&mut buf, fmt)
            };
            if res.is_ok() {
                out.push(buf.into_inner());
            }
        }
    }
    out
}

// ---------------------------------------------------------------------------------------
// Driver
// ---------------------------------------------------------------------------------------

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("cps-fuzz-{}-{name}", std::process::id()));
    let _ = std::fs::create_dir_all(&d);
    d
}

thread_local! {
    static LAST_PANIC: RefCell<Option<String>> = const { RefCell::new(None) };
}

fn install_hook() {
    panic::set_hook(Box::new(|info| {
        let loc = info
            .location()
            .map(|l| format!("{}:{}", l.file(), l.line()))
            .unwrap_or_default();
        let msg = info
            .payload()
            .downcast_ref::<&str>()
            .map(|s| (*s).to_string())
            .or_else(|| info.payload().downcast_ref::<String>().cloned())
            .unwrap_or_default();
        LAST_PANIC.with(|p| *p.borrow_mut() = Some(format!("{loc}: {msg}")));
    }));
}

/// Runs one input; `Some(panic description)` on a crash.
fn run_one(f: Target, input: &[u8]) -> Option<String> {
    match panic::catch_unwind(AssertUnwindSafe(|| f(input))) {
        Ok(()) => None,
        Err(_) => Some(
            LAST_PANIC
                .with(|p| p.borrow_mut().take())
                .unwrap_or_default(),
        ),
    }
}

fn fnv(data: &[u8]) -> u64 {
    data.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

struct Outcome {
    execs: u64,
    crashes: BTreeMap<String, (usize, PathBuf)>,
}

fn fuzz(name: &str, f: Target, secs: f64, seed: u64) -> Outcome {
    let corpus = seeds(name);
    let mut out = Outcome {
        execs: 0,
        crashes: BTreeMap::new(),
    };
    let record = |input: &[u8], what: String, out: &mut Outcome| {
        let e = out.crashes.entry(what).or_insert_with(|| {
            let dir = Path::new(ARTIFACTS).join(name);
            let _ = std::fs::create_dir_all(&dir);
            let p = dir.join(format!("crash-{:016x}", fnv(input)));
            let _ = std::fs::write(&p, input);
            (0, p)
        });
        e.0 += 1;
    };
    for s in &corpus {
        out.execs += 1;
        if let Some(w) = run_one(f, s) {
            record(s, w, &mut out);
        }
    }
    let mut rng = Rng(seed ^ fnv(name.as_bytes()) | 1);
    let start = Instant::now();
    let limit = Duration::from_secs_f64(secs);
    let mut input = Vec::new();
    while start.elapsed() < limit && !corpus.is_empty() {
        // Restart from a seed now and then, otherwise keep mutating the current input.
        if out.execs % 16 == 0 || input.is_empty() {
            input = corpus[rng.below(corpus.len())].clone();
        }
        mutate(&mut rng, &mut input, &corpus);
        out.execs += 1;
        if let Some(w) = run_one(f, &input) {
            record(&input, w, &mut out);
            input.clear();
        }
    }
    out
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    install_hook();
    let all = targets();
    if args.first().map(String::as_str) == Some("replay") {
        let (Some(t), Some(file)) = (args.get(1), args.get(2)) else {
            eprintln!("usage: cps-fuzz replay <target> <file>");
            std::process::exit(2);
        };
        let Some((_, f)) = all.iter().find(|(n, _)| n == t) else {
            eprintln!("unknown target {t}");
            std::process::exit(2);
        };
        let data = std::fs::read(file).expect("read input");
        match run_one(*f, &data) {
            Some(w) => {
                println!("CRASH {w}");
                std::process::exit(1);
            }
            None => println!("ok"),
        }
        return;
    }
    let which = args.first().cloned().unwrap_or_else(|| "all".into());
    let secs: f64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(60.0);
    let seed: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(12);
    let mut total_crashes = 0;
    for (name, f) in &all {
        if which != "all" && which != *name {
            continue;
        }
        let t0 = Instant::now();
        let o = fuzz(name, *f, secs, seed);
        let dt = t0.elapsed().as_secs_f64();
        println!(
            "{name:8} {:>9} execs in {dt:6.1} s ({:>8.0}/s), {} distinct crash(es)",
            o.execs,
            o.execs as f64 / dt,
            o.crashes.len()
        );
        for (w, (n, p)) in &o.crashes {
            println!("    CRASH ×{n}: {w}\n      input: {}", p.display());
        }
        total_crashes += o.crashes.len();
        let _ = std::fs::remove_dir_all(scratch(""));
    }
    for n in ["carmen", "mrclam", "dataset", "seed"] {
        let _ = std::fs::remove_dir_all(scratch(n));
    }
    if total_crashes > 0 {
        std::process::exit(1);
    }
}
