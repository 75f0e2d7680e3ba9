//! The synthetic test set with exact truth (`cps_laser::testset`): accuracy on the held-out
//! seeds (bounds near the measured figures, see docs/laser.md), the no-return
//! handling through the CARMEN reader, and a golden summary of a few scans
//! (`REGENERATE=1` rewrites it).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use cps_laser::evaluation::{Rules, Score, score};
use cps_laser::testset::{Scanner, TestSetOptions, TruthScan, generate, write_carmen};
use cps_laser::{SegmentationOptions, Segmenter};
use serde::{Deserialize, Serialize};

const GOLDEN: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../data/laser/golden/testset-seed101.json"
);

fn run(seeds: &[u64], n: usize) -> Score {
    let mut seg = Segmenter::new(SegmentationOptions::default()).unwrap();
    let mut total = Score::default();
    for &s in seeds {
        for t in generate(s, n) {
            let f = seg.segment(&t.scan).unwrap();
            total.add(&score(&t, &f, &Rules::default()));
        }
    }
    total
}

/// Held-out seeds only (the defaults were chosen on the tuning seeds).
#[test]
fn held_out_goals() {
    let ts = TestSetOptions::default();
    let s = run(&ts.check_seeds, 60);
    let (sr, sa) = s.sigmas();
    println!(
        "held out: {} scans, TPR {:.4} ({} pieces), multi-spurious {}/{}, precision {:.4} ({} segments), \
         phantom {}, σρ {:.2} mm σα {:.3}°, NEES {:.3}, corners {:.4} (concave {}/{}, convex {}/{}), \
         median {:.2} mm NEES {:.2}, doors {:.4} ({}/{})",
        s.scans,
        s.tpr(),
        s.pieces,
        s.detected_multi_spurious,
        s.pieces_multi_spurious,
        s.precision(),
        s.segments,
        s.phantom,
        sr * 1e3,
        sa.to_degrees(),
        s.mean_nees(),
        s.corner_recall(),
        s.found_concave,
        s.corners_concave,
        s.found_convex,
        s.corners_convex,
        s.corner_median_error() * 1e3,
        s.corner_mean_nees(),
        s.door_recall(),
        s.found_jambs,
        s.jambs
    );
    // Bounds near the figures measured on these seeds (docs/laser.md); where they are
    // looser than the goals, the goal is missed and reported there.
    assert_eq!(s.phantom, 0);
    assert!(s.dropped >= s.no_return);
    assert!(s.tpr() >= 0.93, "TPR {}", s.tpr());
    assert!(s.precision() >= 0.93, "precision {}", s.precision());
    assert!(sr <= 0.010 && sa <= 0.4f64.to_radians(), "{sr} {sa}");
    assert!(
        (1.8..=5.5).contains(&s.mean_nees()),
        "NEES {}",
        s.mean_nees()
    );
    assert!(s.corner_recall() >= 0.75, "corners {}", s.corner_recall());
    assert!(s.corner_median_error() <= 0.005);
    assert!(s.door_recall() >= 0.68, "doors {}", s.door_recall());
}

/// An 8 m scanner's log (no-return code 8.000, stated by `PARAM laser_front_laser_max`) read
/// back through the CARMEN reader: every no-return beam is dropped, no segment lies on the
/// 8 m arc, and the result equals the one of the in-memory scans.
#[test]
fn eight_metre_scanner_log_has_no_phantom_segments() {
    let all = generate(102, 80);
    let short: Vec<&TruthScan> = all
        .iter()
        .filter(|t| t.scanner == Scanner::Short8mCoarse)
        .collect();
    assert!(short.len() >= 10);
    let mut log = Vec::new();
    write_carmen(&short, &mut log).unwrap();
    let recs: Vec<_> = cps_laser::carmen::CarmenReader::new(&log[..])
        .lasers()
        .collect::<Result<_, _>>()
        .unwrap();
    let mut seg = Segmenter::new(SegmentationOptions::default()).unwrap();
    let mut total = Score::default();
    for (r, t) in recs.iter().zip(&short) {
        let f = seg.segment(&r.scan).unwrap();
        assert_eq!(f.drops.no_return, t.scan.len() - t.scan.valid_count());
        total.add(&score(t, &f, &Rules::default()));
    }
    println!(
        "8 m scanner log: {} no-return beams, {} dropped",
        total.no_return, total.dropped
    );
    assert!(total.no_return > 0);
    assert_eq!(total.phantom, 0);
    assert!(total.dropped >= total.no_return);
}

#[derive(Serialize, Deserialize, PartialEq, Debug)]
struct Golden {
    index: usize,
    dropped: usize,
    segments: Vec<[f64; 5]>,
    outliers: Vec<Vec<usize>>,
    features: Vec<(String, [f64; 2])>,
}

fn round(v: f64) -> f64 {
    (v * 1e6).round() / 1e6
}

/// A summary of the first 12 scans of held-out seed 101.
#[test]
fn golden_testset_seed_101() {
    let mut seg = Segmenter::new(SegmentationOptions::default()).unwrap();
    let got: Vec<Golden> = generate(101, 12)
        .iter()
        .map(|t| {
            let f = seg.segment(&t.scan).unwrap();
            Golden {
                index: t.index,
                dropped: f.dropped,
                segments: f
                    .segments
                    .iter()
                    .map(|s| {
                        [
                            s.beams[0] as f64,
                            s.beams[1] as f64,
                            round(s.line.rho),
                            round(s.line.alpha),
                            round(s.length()),
                        ]
                    })
                    .collect(),
                outliers: f
                    .segments
                    .iter()
                    .map(|s| s.outliers.iter().map(|&k| f.points[k].beam).collect())
                    .collect(),
                features: f
                    .features
                    .iter()
                    .map(|p| {
                        (
                            format!("{:?}", p.kind),
                            [round(p.position().x), round(p.position().y)],
                        )
                    })
                    .collect(),
            }
        })
        .collect();
    if std::env::var("REGENERATE").is_ok_and(|v| v == "1") {
        std::fs::write(GOLDEN, serde_json::to_string_pretty(&got).unwrap() + "\n").unwrap();
        return;
    }
    let text = std::fs::read_to_string(GOLDEN).expect("golden file missing: REGENERATE=1");
    let want: Vec<Golden> = serde_json::from_str(&text).unwrap();
    assert_eq!(want.len(), got.len());
    for (w, g) in want.iter().zip(&got) {
        assert_eq!(
            (
                w.index,
                w.dropped,
                &w.outliers,
                w.segments.len(),
                w.features.len()
            ),
            (
                g.index,
                g.dropped,
                &g.outliers,
                g.segments.len(),
                g.features.len()
            )
        );
        for (a, b) in w.segments.iter().zip(&g.segments) {
            for (x, y) in a.iter().zip(b) {
                assert!((x - y).abs() <= 2e-6, "scan {}: {a:?} vs {b:?}", g.index);
            }
        }
        for (a, b) in w.features.iter().zip(&g.features) {
            assert_eq!(a.0, b.0);
            assert!((a.1[0] - b.1[0]).abs() <= 2e-6 && (a.1[1] - b.1[1]).abs() <= 2e-6);
        }
    }
}
