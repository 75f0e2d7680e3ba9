//! Writes scans of the synthetic test set as a CARMEN log (FLASER lines with the scanner's
//! `PARAM laser_front_laser_max`), e.g. to measure `cps segment` end to end.
//!
//! `cargo run --release -p cps-laser --example testset_log -- OUT.log [scans] [sick|8m|8m-fine] [seed]`
#![allow(clippy::unwrap_used, clippy::expect_used)]

use cps_laser::testset::{Scanner, TruthScan, generate, write_carmen};

fn main() {
    let mut args = std::env::args().skip(1);
    let path = args.next().expect("OUT.log");
    let n: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(20_000);
    let scanner = match args.next().as_deref() {
        Some("8m") => Scanner::Short8mCoarse,
        Some("8m-fine") => Scanner::Short8mFine,
        _ => Scanner::Sick,
    };
    let seed: u64 = args.next().and_then(|a| a.parse().ok()).unwrap_or(201);
    let mut kept: Vec<TruthScan> = Vec::with_capacity(n);
    let mut s = seed;
    while kept.len() < n {
        kept.extend(
            generate(s, 400)
                .into_iter()
                .filter(|t| t.scanner == scanner),
        );
        s += 1;
    }
    kept.truncate(n);
    let refs: Vec<&TruthScan> = kept.iter().collect();
    let mut f = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
    write_carmen(&refs, &mut f).unwrap();
    println!("wrote {n} {scanner:?} scans to {path}");
}
