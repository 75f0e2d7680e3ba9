//! Scores the segmentation on the synthetic test set with exact truth (`cps_laser::testset`)
//! under the matching rules of `cps_laser::evaluation`, on the tuning seeds and on the
//! held-out seeds separately, and prints the figures as a Markdown table (docs/laser.md).
//!
//! `cargo run --release -p cps-laser --example evaluate -- [scans_per_seed] [NAME=VALUE ...]`
//!
//! `NAME=VALUE` overrides a numeric `SegmentationOptions` field (e.g. `trim_sigmas=3`), for
//! tuning on the tuning seeds.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use cps_laser::evaluation::{Rules, Score, score};
use cps_laser::testset::{TestSetOptions, generate};
use cps_laser::{SegmentationOptions, Segmenter};

fn run(seeds: &[u64], n: usize, options: &SegmentationOptions) -> Score {
    let mut seg = Segmenter::new(options.clone()).unwrap();
    let rules = Rules::default();
    let mut total = Score::default();
    for &s in seeds {
        for t in generate(s, n) {
            let f = seg.segment(&t.scan).unwrap();
            total.add(&score(&t, &f, &rules));
        }
    }
    total
}

fn main() {
    let mut args = std::env::args().skip(1);
    let n: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(100);
    let mut options = serde_json::to_value(SegmentationOptions::default()).unwrap();
    for a in args {
        let (k, v) = a.split_once('=').expect("NAME=VALUE");
        let v: f64 = v.parse().expect("a number");
        let slot = options.get_mut(k).expect("an option name");
        *slot = if slot.is_u64() {
            serde_json::json!(v as u64)
        } else {
            serde_json::json!(v)
        };
    }
    let options: SegmentationOptions = serde_json::from_value(options).unwrap();
    let ts = TestSetOptions {
        scans_per_seed: n,
        ..Default::default()
    };
    let tune = run(&ts.tune_seeds, n, &options);
    let check = run(&ts.check_seeds, n, &options);
    println!(
        "| figure | tuned on (seeds {:?}) | held out (seeds {:?}) | goal |",
        ts.tune_seeds, ts.check_seeds
    );
    println!("| --- | --- | --- | --- |");
    let row = |name: &str, f: &dyn Fn(&Score) -> String, goal: &str| {
        println!("| {name} | {} | {} | {goal} |", f(&tune), f(&check));
    };
    row("scans", &|s| s.scans.to_string(), "");
    row(
        "true pieces / detected (TPR)",
        &|s| format!("{} / {} ({:.3})", s.pieces, s.detected, s.tpr()),
        "TPR ≥ 0.95",
    );
    row(
        "pieces with ≥ 2 spurious returns: TPR",
        &|s| {
            format!(
                "{:.3} ({} pieces)",
                s.detected_multi_spurious as f64 / s.pieces_multi_spurious.max(1) as f64,
                s.pieces_multi_spurious
            )
        },
        "",
    );
    row(
        "segments / strict precision",
        &|s| format!("{} / {:.3}", s.segments, s.precision()),
        "≥ 0.97",
    );
    row(
        "phantom segments (no-return arc)",
        &|s| s.phantom.to_string(),
        "0",
    );
    row(
        "σΔρ / σΔα, all detecting segments",
        &|s| {
            let (r, a) = s.sigmas();
            format!("{:.2} mm / {:.3}°", r * 1e3, a.to_degrees())
        },
        "≤ 8 mm / ≤ 0.25°",
    );
    row(
        "σΔρ / σΔα, segments ≥ 1 m",
        &|s| {
            let (r, a) = s.sigmas_longer(1.0);
            format!("{:.2} mm / {:.3}°", r * 1e3, a.to_degrees())
        },
        "",
    );
    row(
        "(ρ, α) NEES mean",
        &|s| format!("{:.3} ({} segments)", s.mean_nees(), s.errors.len()),
        "[1.8, 2.2]",
    );
    row(
        "corner recall concave / convex / all",
        &|s| {
            format!(
                "{}/{} / {}/{} / {:.3}",
                s.found_concave,
                s.corners_concave,
                s.found_convex,
                s.corners_convex,
                s.corner_recall()
            )
        },
        "≥ 0.90",
    );
    row(
        "corner median error / mean NEES",
        &|s| {
            format!(
                "{:.2} mm / {:.2}",
                s.corner_median_error() * 1e3,
                s.corner_mean_nees()
            )
        },
        "≤ 5 mm",
    );
    row(
        "corner features not at a true corner",
        &|s| format!("{} of {}", s.corner_false, s.corner_features),
        "",
    );
    row(
        "door-frame recall",
        &|s| format!("{}/{} ({:.3})", s.found_jambs, s.jambs, s.door_recall()),
        "≥ 0.85",
    );
    row(
        "beams dropped / true no-return beams",
        &|s| format!("{} / {}", s.dropped, s.no_return),
        "",
    );
}
