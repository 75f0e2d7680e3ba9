//! `cps-fuzz`: the stable-toolchain companion of the libFuzzer targets (see
//! `docs/fuzzing.md`).
//!
//! * `cps-fuzz list` — the target names;
//! * `cps-fuzz seeds <target> <dir>` — writes the target's seeds (built from `data/`) into
//!   `dir` (`run.sh` fills `fuzz/corpus/<target>/` with it);
//! * `cps-fuzz replay <target> <file>...` — runs inputs (e.g. a libFuzzer crash artifact)
//!   through the target, reports a panic and exits 1;
//! * `cps-fuzz run <target|all> [seconds] [seed]` — the fallback when libFuzzer cannot be
//!   built (`run.sh --stable`): a seeded, coverage-blind mutation loop (bit flips,
//!   interesting bytes and tokens, deletions, duplications, splices) over the same target
//!   functions, every input under `catch_unwind`; crashes go to `fuzz/artifacts/<target>/`.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::panic::{self, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use cps_fuzz::{MAX_INPUT, TARGETS, Target, seeds::seeds};

const ARTIFACTS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/artifacts");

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
// Stable driver
// ---------------------------------------------------------------------------------------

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
        if out.execs.is_multiple_of(16) || input.is_empty() {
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

fn usage() -> ! {
    eprintln!(
        "usage: cps-fuzz list | seeds <target> <dir> | replay <target> <file>... | run <target|all> [seconds] [seed]"
    );
    std::process::exit(2);
}

fn find(name: &str) -> Target {
    cps_fuzz::target(name).unwrap_or_else(|| {
        eprintln!("unknown target {name}");
        std::process::exit(2)
    })
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let arg = |i: usize| args.get(i).map(String::as_str);
    match arg(0) {
        Some("list") => {
            for (n, _) in TARGETS {
                println!("{n}");
            }
        }
        Some("seeds") => {
            let (Some(t), Some(dir)) = (arg(1), arg(2)) else {
                usage()
            };
            find(t);
            let dir = Path::new(dir);
            std::fs::create_dir_all(dir).expect("create the seed directory");
            let s = seeds(t);
            for (i, s) in s.iter().enumerate() {
                std::fs::write(dir.join(format!("seed-{i:03}")), s).expect("write a seed");
            }
            cps_fuzz::clean_scratch();
            println!("{t}: {} seeds in {}", s.len(), dir.display());
        }
        Some("replay") => {
            let Some(t) = arg(1) else { usage() };
            let f = find(t);
            install_hook();
            let mut crashed = 0;
            for file in &args[2..] {
                let data = std::fs::read(file).expect("read input");
                match run_one(f, &data) {
                    Some(w) => {
                        println!("{file}: CRASH {w}");
                        crashed += 1;
                    }
                    None => println!("{file}: ok"),
                }
            }
            cps_fuzz::clean_scratch();
            if crashed > 0 {
                std::process::exit(1);
            }
        }
        Some("run") => {
            let which = arg(1).unwrap_or("all");
            let secs: f64 = arg(2).and_then(|s| s.parse().ok()).unwrap_or(60.0);
            let seed: u64 = arg(3).and_then(|s| s.parse().ok()).unwrap_or(12);
            install_hook();
            let mut total_crashes = 0;
            println!(
                "{:20} {:>10} {:>8} {:>9}",
                "target", "execs", "exec/s", "crashes"
            );
            for (name, f) in TARGETS {
                if which != "all" && which != *name {
                    continue;
                }
                let t0 = Instant::now();
                let o = fuzz(name, *f, secs, seed);
                let dt = t0.elapsed().as_secs_f64();
                println!(
                    "{name:20} {:>10} {:>8.0} {:>9}",
                    o.execs,
                    o.execs as f64 / dt,
                    o.crashes.len()
                );
                for (w, (n, p)) in &o.crashes {
                    println!("    CRASH x{n}: {w}\n      input: {}", p.display());
                }
                total_crashes += o.crashes.len();
            }
            cps_fuzz::clean_scratch();
            if total_crashes > 0 {
                std::process::exit(1);
            }
        }
        _ => usage(),
    }
}
