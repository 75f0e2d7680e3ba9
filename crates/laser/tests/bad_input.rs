//! Bad input gives a typed error or an empty result, never a panic; random input keeps the
//! output's invariants (finite, PSD covariances, the sensor on each segment's +y side).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use cps_laser::carmen::CarmenReader;
use cps_laser::{BeamAngles, LaserError, Scan, SegmentationOptions, Segmenter};
use cps_spmodel::{Location, validate_covariance};
use proptest::prelude::*;

fn segmenter() -> Segmenter {
    Segmenter::new(SegmentationOptions::default()).unwrap()
}

#[test]
fn empty_and_all_invalid_scans_give_empty_results() {
    let mut s = segmenter();
    let out = s.segment(&Scan::uniform(0.0, 0.01, vec![])).unwrap();
    assert!(out.points.is_empty() && out.segments.is_empty() && out.features.is_empty());
    let out = s
        .segment(&Scan::uniform(
            0.0,
            0.01,
            vec![f64::NAN, 81.91, -1.0, f64::INFINITY, 0.0],
        ))
        .unwrap();
    assert_eq!((out.beams, out.dropped, out.segments.len()), (5, 5, 0));
}

#[test]
fn nan_ranges_are_dropped_not_used() {
    let n = 181;
    let inc = 1f64.to_radians();
    let mut ranges: Vec<f64> = (0..n)
        .map(|i| 2.0 / (-std::f64::consts::FRAC_PI_4 + i as f64 * inc * 0.5).cos())
        .collect();
    for i in (0..n).step_by(7) {
        ranges[i] = f64::NAN;
    }
    let scan = Scan::uniform(-std::f64::consts::FRAC_PI_4, inc * 0.5, ranges);
    let out = segmenter().segment(&scan).unwrap();
    assert_eq!(out.dropped, n.div_ceil(7));
    assert!(out.points.iter().all(|p| p.range.is_finite()));
    assert_eq!(out.segments.len(), 1);
}

#[test]
fn structural_errors_are_typed() {
    let mut s = segmenter();
    let mut scan = Scan::uniform(0.0, 0.01, vec![1.0; 4]);
    scan.angles = BeamAngles::Explicit(vec![0.0, 0.1, 0.2]);
    assert!(matches!(
        s.segment(&scan),
        Err(LaserError::LengthMismatch {
            angles: 3,
            ranges: 4
        })
    ));
    scan.angles = BeamAngles::Explicit(vec![0.0, 0.1, f64::NAN, 0.3]);
    assert!(matches!(
        s.segment(&scan),
        Err(LaserError::InvalidAngles { index: 2, .. })
    ));
    let scan = Scan::uniform(0.0, -0.01, vec![1.0; 4]);
    assert!(matches!(
        s.segment(&scan),
        Err(LaserError::InvalidAngles { .. })
    ));
    let scan =
        Scan::uniform(0.0, 0.01, vec![1.0; 4]).with_sensor(Location::new(f64::NAN, 0.0, 0.0));
    assert!(matches!(
        s.segment(&scan),
        Err(LaserError::InvalidScanParameter { .. })
    ));
    let mut scan = Scan::uniform(0.0, 0.01, vec![1.0; 4]);
    scan.noise.sigma_range = -1.0;
    assert!(s.segment(&scan).is_err());
    let bad = SegmentationOptions {
        min_points: 1,
        ..Default::default()
    };
    assert!(matches!(
        Segmenter::new(bad),
        Err(LaserError::InvalidOption {
            name: "min_points",
            ..
        })
    ));
}

#[test]
fn truncated_and_garbled_log_lines() {
    let log = "FLASER 361 1.0 2.0\nFLASER 3 1.0 abc 1.0 0 0 0 0 0 0 1 h 1\n\
               ROBOTLASER1 0 -1.5 3.0\nODOM 1 2 nan_x 0 0 0\nRAWLASER1 0 0 1 0.5 20 0 0 2 1\n\u{0}\u{1}garbage\n";
    let r: Vec<_> = CarmenReader::new(log.as_bytes()).collect();
    assert!(matches!(r[0], Err(LaserError::Truncated { line: 1, .. })));
    assert!(matches!(
        r[1],
        Err(LaserError::BadField {
            line: 2,
            field: 3,
            ..
        })
    ));
    assert!(matches!(r[2], Err(LaserError::Truncated { line: 3, .. })));
    assert!(matches!(r[3], Err(LaserError::BadField { line: 4, .. })));
    assert!(matches!(r[4], Err(LaserError::Truncated { line: 5, .. })));
    assert_eq!(r.len(), 5); // the garbage line is an unknown message: skipped
    // Invalid UTF-8 is an I/O error with the line number.
    let bytes: &[u8] = b"ODOM 1 2 3 0 0 0\n\xff\xfe\n";
    let r: Vec<_> = CarmenReader::new(bytes).collect();
    assert!(r[0].is_ok());
    assert!(matches!(r[1], Err(LaserError::Io { line: 2, .. })));
    // A missing file.
    assert!(matches!(
        CarmenReader::open("/nonexistent/log.clf", Default::default()),
        Err(LaserError::Io { .. })
    ));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn random_log_lines_never_panic(line in "(FLASER|ODOM|PARAM|ROBOTLASER1|RAWLASER3)( [-0-9.eEna]{1,6}){0,40}") {
        let _ = CarmenReader::new(line.as_bytes()).collect::<Vec<_>>();
    }

    #[test]
    fn random_scans_keep_invariants(
        ranges in proptest::collection::vec(prop_oneof![0.0f64..12.0, Just(f64::NAN), Just(81.91)], 0..400),
        start in -3.0f64..0.0,
        inc in 0.002f64..0.03,
        sx in -0.5f64..0.5, sphi in -1.0f64..1.0,
    ) {
        let scan = Scan::uniform(start, inc, ranges).with_sensor(Location::new(sx, 0.1, sphi));
        let out = segmenter().segment(&scan).unwrap();
        for s in &out.segments {
            validate_covariance(&s.segment.edge.cov, 2).unwrap();
            prop_assert!(s.segment.edge.loc.is_finite() && s.length() >= 0.0);
            // The sensor lies on the +y side (beam-order direction convention).
            let q = s.segment.edge.loc.inverse_transform_point(&scan.x_rs.translation());
            prop_assert!(q.y > -0.05, "sensor at y = {}", q.y);
        }
        for f in &out.features {
            validate_covariance(&f.entity.cov, 2).unwrap();
        }
    }
}
