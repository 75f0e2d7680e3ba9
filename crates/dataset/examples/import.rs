//! Imports a real log into a dataset directory, reads it back, prints what it did.
//!
//! ```text
//! cargo run -p cps-dataset --example import -- carmen <log> <out> [--join <table> |
//!     --corrected <log> | --log-poses] [--only-reference] [--gz]
//! cargo run -p cps-dataset --example import -- mrclam <dir> <out> [--robot N]
//!     [--start S] [--duration S] [--gz]
//! ```
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;
use std::time::Instant;

use cps_dataset::*;

fn arg_after(args: &[String], flag: &str) -> Option<String> {
    args.iter()
        .position(|a| a == flag)
        .and_then(|i| args.get(i + 1).cloned())
}

fn dir_size(dir: &std::path::Path) -> u64 {
    std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.metadata().map_or(0, |m| m.len()))
        .sum()
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 3 {
        eprintln!("usage: import carmen|mrclam <input> <out> [options]");
        std::process::exit(2);
    }
    let (input, out) = (PathBuf::from(&args[1]), PathBuf::from(&args[2]));
    let t = Instant::now();
    let ds = match args[0].as_str() {
        "carmen" => {
            let reference = if let Some(j) = arg_after(&args, "--join") {
                CarmenReference::JoinTable(j.into())
            } else if let Some(c) = arg_after(&args, "--corrected") {
                CarmenReference::CorrectedLog(c.into())
            } else if args.iter().any(|a| a == "--log-poses") {
                CarmenReference::LogPoses
            } else {
                CarmenReference::None
            };
            let options = CarmenImportOptions {
                only_reference_steps: args.iter().any(|a| a == "--only-reference"),
                ..CarmenImportOptions::default()
            };
            let (ds, stats) = import_carmen(&input, &reference, &options).unwrap();
            println!("{stats:?}");
            ds
        }
        "mrclam" => {
            let options = MrclamOptions {
                robot: arg_after(&args, "--robot").map_or(3, |s| s.parse().unwrap()),
                start: arg_after(&args, "--start").map_or(0.0, |s| s.parse().unwrap()),
                duration: arg_after(&args, "--duration").map(|s| s.parse().unwrap()),
                ..MrclamOptions::default()
            };
            let (ds, stats) = import_mrclam(&input, &options).unwrap();
            println!("{stats:?}");
            ds
        }
        other => panic!("unknown importer {other}"),
    };
    let t_import = t.elapsed();
    let t = Instant::now();
    let gz = args.iter().any(|a| a == "--gz");
    ds.write_with(&out, &WriteOptions { compress_laser: gz })
        .unwrap();
    let t_write = t.elapsed();
    let t = Instant::now();
    let back = Dataset::load(&out).unwrap();
    let t_load = t.elapsed();
    assert_eq!(back, ds, "round trip");
    println!("{}", ds.manifest.description);
    println!("{}", back.summary());
    println!(
        "{} steps; import {t_import:.2?}, write {t_write:.2?}, load {t_load:.2?}; {} bytes in {}",
        ds.steps(),
        dir_size(&out),
        out.display()
    );
}
