//! Real scans (MIT CSAIL raw log, Intel corrected log; copies in data/laser/): the CARMEN
//! reader, coverage of the valid points by segments, determinism and golden files
//! (`REGENERATE=1` rewrites them).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use cps_laser::carmen::{CarmenOptions, CarmenReader, CarmenRecord, LaserRecord, read_scans};
use cps_laser::{ScanFeatures, SegmentationOptions, Segmenter, segment_scans};
use serde::Serialize;

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/laser/");
const MIT: &str = "mit-csail-first300.clf.gz";
const INTEL: &str = "intel-corrected-first200.log.gz";

fn load(name: &str) -> Vec<LaserRecord> {
    read_scans(format!("{DATA}{name}"), CarmenOptions::default()).unwrap()
}

#[test]
fn reader_counts_and_fields() {
    let mit = load(MIT);
    assert_eq!(mit.len(), 300);
    assert!(mit.iter().all(|r| r.scan.len() == 361));
    // Raw log: the pose triple equals the odometry triple.
    assert!(mit.iter().all(|r| r.x_wr == r.odometry));
    assert!((mit[299].logger_timestamp - 63.872575).abs() < 1e-9);
    let recs: Vec<CarmenRecord> =
        CarmenReader::open(format!("{DATA}{INTEL}"), CarmenOptions::default())
            .unwrap()
            .collect::<Result<_, _>>()
            .unwrap();
    let odom = recs
        .iter()
        .filter(|r| matches!(r, CarmenRecord::Odom(_)))
        .count();
    let params = recs
        .iter()
        .filter(|r| matches!(r, CarmenRecord::Param { .. }))
        .count();
    let lasers: Vec<&LaserRecord> = recs
        .iter()
        .filter_map(|r| match r {
            CarmenRecord::Laser(l) => Some(l),
            _ => None,
        })
        .collect();
    assert_eq!((lasers.len(), odom, params), (200, 3825, 2));
    assert!(lasers.iter().all(|l| l.scan.len() == 180));
    // Line numbers are 1-based and increasing.
    assert!(lasers.windows(2).all(|w| w[0].line < w[1].line));
    // 81.83 = no return is dropped.
    assert!(lasers.iter().any(|l| l.scan.valid_count() < 180));
}

fn coverage(records: &[LaserRecord], options: &SegmentationOptions) -> (f64, usize, usize) {
    let scans: Vec<_> = records.iter().map(|r| r.scan.clone()).collect();
    let out = segment_scans(&scans, options).unwrap();
    let (mut inside, mut total, mut segs) = (0.0, 0usize, 0usize);
    for f in &out {
        inside += f.explained_fraction(3.0) * f.points.len() as f64;
        total += f.points.len();
        segs += f.segments.len();
    }
    (inside / total as f64, total, segs)
}

/// ≥ 85 % of the valid points lie within 3σ of a segment with the `dense` preset and a
/// range noise of 2 cm (these logs print ranges to 1 cm, and the MIT scans interleave two
/// half-degree sweeps). The default options keep only walls worth mapping; their coverage
/// is printed for the record.
#[test]
fn most_valid_points_lie_within_3_sigma_of_a_segment() {
    let noisy = CarmenOptions {
        noise: cps_laser::NoiseModel {
            sigma_range: 0.02,
            ..Default::default()
        },
        ..Default::default()
    };
    for name in [MIT, INTEL] {
        let recs = read_scans(format!("{DATA}{name}"), noisy.clone()).unwrap();
        let (frac, points, segs) = coverage(&recs, &SegmentationOptions::dense());
        let (frac_default, _, segs_default) =
            coverage(&load(name), &SegmentationOptions::default());
        println!(
            "{name}: {points} valid points; dense: {segs} segments, {:.1} % within 3σ; \
             default (σ 1 cm): {segs_default} segments, {:.1} %",
            100.0 * frac,
            100.0 * frac_default
        );
        assert!(frac >= 0.85, "{name}: only {frac}");
    }
}

#[test]
fn segmentation_is_deterministic_and_parallel_equals_sequential() {
    let recs = load(MIT);
    let scans: Vec<_> = recs.iter().take(60).map(|r| r.scan.clone()).collect();
    let par = segment_scans(&scans, &SegmentationOptions::default()).unwrap();
    let mut seg = Segmenter::new(SegmentationOptions::default()).unwrap();
    let mut reused = ScanFeatures::default();
    for (s, p) in scans.iter().zip(&par) {
        seg.segment_into(s, &mut reused).unwrap();
        assert_eq!(&reused, p);
        assert_eq!(&seg.segment(s).unwrap(), p);
    }
}

/// What the golden files hold per scan: rounded so that they read well and survive
/// last-digit differences of libm between platforms.
#[derive(Serialize, serde::Deserialize, PartialEq, Debug)]
struct Golden {
    scan: usize,
    dropped: usize,
    segments: Vec<[f64; 7]>,
    features: Vec<(String, [f64; 2])>,
}

fn round(v: f64) -> f64 {
    (v * 1e6).round() / 1e6
}

fn golden(name: &str, every: usize) {
    let recs = load(name);
    let mut seg = Segmenter::new(SegmentationOptions::default()).unwrap();
    let mut all = Vec::new();
    for (i, r) in recs.iter().enumerate().step_by(every) {
        let f = seg.segment(&r.scan).unwrap();
        let segments = f
            .segments
            .iter()
            .map(|s| {
                let (a, b) = s.endpoints();
                [
                    round(a.x),
                    round(a.y),
                    round(b.x),
                    round(b.y),
                    round(s.line.rho),
                    round(s.line.alpha),
                    round(s.line.cov[(1, 1)].sqrt()),
                ]
            })
            .collect();
        let features = f
            .features
            .iter()
            .map(|p| {
                (
                    format!("{:?}", p.kind),
                    [round(p.position().x), round(p.position().y)],
                )
            })
            .collect();
        all.push(Golden {
            scan: i,
            dropped: f.dropped,
            segments,
            features,
        });
    }
    let path = format!("{DATA}golden/{}.json", name.split('.').next().unwrap());
    if std::env::var("REGENERATE").is_ok_and(|v| v == "1") {
        std::fs::create_dir_all(format!("{DATA}golden")).unwrap();
        std::fs::write(&path, serde_json::to_string_pretty(&all).unwrap() + "\n").unwrap();
        return;
    }
    let text = std::fs::read_to_string(&path).expect("golden file missing: run with REGENERATE=1");
    let want: Vec<Golden> = serde_json::from_str(&text).unwrap();
    assert_eq!(want.len(), all.len());
    for (w, g) in want.iter().zip(&all) {
        assert_eq!(
            (w.scan, w.dropped, w.segments.len(), w.features.len()),
            (g.scan, g.dropped, g.segments.len(), g.features.len()),
            "scan {}",
            g.scan
        );
        for (a, b) in w.segments.iter().zip(&g.segments) {
            for (x, y) in a.iter().zip(b) {
                assert!((x - y).abs() <= 2e-6, "scan {}: {a:?} vs {b:?}", g.scan);
            }
        }
        for (a, b) in w.features.iter().zip(&g.features) {
            assert_eq!(a.0, b.0);
            assert!((a.1[0] - b.1[0]).abs() <= 2e-6 && (a.1[1] - b.1[1]).abs() <= 2e-6);
        }
    }
}

#[test]
fn golden_mit_csail() {
    golden(MIT, 30);
}

#[test]
fn golden_intel() {
    golden(INTEL, 20);
}

/// Each segment's edge covariance `C_E` and its (ρ, α) line agree with the SPmodel's own
/// conversion (`Line::from_edge`), on every segment of the real scans.
#[test]
fn edge_and_line_agree_with_spmodel_conversion() {
    let recs = load(INTEL);
    let mut seg = Segmenter::new(SegmentationOptions::default()).unwrap();
    let mut n = 0;
    for r in &recs {
        for s in &seg.segment(&r.scan).unwrap().segments {
            let l = cps_spmodel::Line::from_edge(&s.segment.edge)
                .unwrap()
                .normalized();
            assert!((l.rho - s.line.rho).abs() < 1e-9);
            assert!(cps_spmodel::normalize_angle(l.alpha - s.line.alpha).abs() < 1e-9);
            assert!((l.cov - s.line.cov).abs().max() < 1e-12);
            n += 1;
        }
    }
    assert!(n > 100);
}
