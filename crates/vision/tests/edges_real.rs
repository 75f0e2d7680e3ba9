//! Vertical edges on real images (data/images, see its README): the long near-vertical
//! structures are found, converging verticals of a tilted camera are handled, and golden
//! files pin the output (`REGENERATE=1 cargo test -p cps-vision --test edges_real` rewrites
//! them).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use cps_vision::edges::{EdgeDetector, EdgeOptions, VerticalEdge, VerticalReference, to_gray};
use serde::{Deserialize, Serialize};

const IMAGES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/images/");
const GOLDEN: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/golden/");

fn load(name: &str) -> image::GrayImage {
    let img = image::open(format!("{IMAGES}{name}")).unwrap();
    to_gray(&img).unwrap().into_owned()
}

/// The golden form of an edge: rounded so that the file stays readable and diffable.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct GoldenEdge {
    column: f64,
    sigma_column: f64,
    slope: f64,
    top: [f64; 2],
    bottom: [f64; 2],
    contrast: f64,
    polarity: String,
}

fn r(x: f64, d: i32) -> f64 {
    let s = 10f64.powi(d);
    (x * s).round() / s
}

fn golden(edges: &[VerticalEdge]) -> Vec<GoldenEdge> {
    edges
        .iter()
        .map(|e| GoldenEdge {
            column: r(e.column, 3),
            sigma_column: r(e.sigma_column, 4),
            slope: r(e.line_slope, 5),
            top: [r(e.top[0], 2), r(e.top[1], 2)],
            bottom: [r(e.bottom[0], 2), r(e.bottom[1], 2)],
            contrast: r(e.contrast, 1),
            polarity: format!("{:?}", e.polarity),
        })
        .collect()
}

/// Compares with (or, with `REGENERATE=1`, writes) the golden file.
fn check_golden(name: &str, edges: &[VerticalEdge]) {
    let path = format!("{GOLDEN}{name}");
    let got = golden(edges);
    if std::env::var("REGENERATE").is_ok_and(|v| v == "1") {
        std::fs::create_dir_all(GOLDEN).unwrap();
        std::fs::write(&path, serde_json::to_string_pretty(&got).unwrap() + "\n").unwrap();
        return;
    }
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("{path}: {e} (run with REGENERATE=1 to create it)"));
    let want: Vec<GoldenEdge> = serde_json::from_str(&text).unwrap();
    assert_eq!(
        got.len(),
        want.len(),
        "{name}: edge count changed (REGENERATE=1 to accept)"
    );
    for (k, (g, w)) in got.iter().zip(&want).enumerate() {
        let close = |a: f64, b: f64, eps: f64| (a - b).abs() <= eps;
        assert!(
            close(g.column, w.column, 2e-3)
                && close(g.sigma_column, w.sigma_column, 2e-4)
                && close(g.slope, w.slope, 2e-5)
                && close(g.top[1], w.top[1], 0.02)
                && close(g.bottom[1], w.bottom[1], 0.02)
                && close(g.contrast, w.contrast, 0.2)
                && g.polarity == w.polarity,
            "{name}: edge {k} changed: {g:?} vs golden {w:?} (REGENERATE=1 to accept)"
        );
    }
}

#[test]
fn york_long_verticals_are_found() {
    let img = load("york_P1020829_indoor.jpg");
    let mut det = EdgeDetector::new(EdgeOptions::default()).unwrap();
    let edges = det.detect(&img, None).unwrap();
    let long40 = edges.iter().filter(|e| e.length >= 40.0).count();
    let long150 = edges.iter().filter(|e| e.length >= 150.0).count();
    println!(
        "york: {} edges, {long40} ≥ 40 px, {long150} ≥ 150 px",
        edges.len()
    );
    // OpenCV's LSD keeps 57 near-vertical segments (within 5°, > 40 px) on this image; we
    // find at least as many within 2° of the columns.
    assert!(long40 >= 57, "{long40}");
    assert!(long150 >= 8, "{long150}");
    // The window mullions right of the stairs (columns 270–280, rows ≈ 105–305) come out as
    // long single edges.
    for u in [271.9, 275.4, 279.4] {
        assert!(
            edges
                .iter()
                .any(|e| (e.column - u).abs() < 1.0 && e.length > 180.0),
            "mullion at {u} missing"
        );
    }
    for e in &edges {
        assert!(e.line_slope.abs() <= 2f64.to_radians().tan() + 1e-12);
        assert!(e.sigma_column > 0.0 && e.sigma_column < 1.0, "{e:?}");
    }
    check_golden("edges_york.json", &edges);
}

#[test]
fn tilted_camera_converging_verticals() {
    let img = load("hypersim_ai_001_001_indoor.jpg");
    // As a level camera, almost nothing is vertical in this image…
    let mut level = EdgeDetector::new(EdgeOptions::default()).unwrap();
    let n_level = level.detect(&img, None).unwrap().len();
    // …with the vanishing point estimated from the data, the converging verticals are found.
    let opts = EdgeOptions {
        vertical: VerticalReference::Estimate,
        ..EdgeOptions::default()
    };
    let mut det = EdgeDetector::new(opts).unwrap();
    let edges = det.detect(&img, None).unwrap();
    let vp = det.vanishing_point().unwrap();
    println!(
        "hypersim: level {n_level}, estimated VP {vp:?}, {} edges",
        edges.len()
    );
    assert!(n_level <= 5, "{n_level}");
    assert!(edges.len() >= 60, "{}", edges.len());
    // The verticals lean (the camera is rolled), all towards one vanishing point far below
    // or above the image.
    let mean_slope = edges.iter().map(|e| e.line_slope).sum::<f64>() / edges.len() as f64;
    assert!(mean_slope.abs() > 0.2, "{mean_slope}");
    assert!(
        vp[2].abs() < 1e-2 || (vp[1] / vp[2]).abs() > 1000.0,
        "{vp:?}"
    );
    for e in &edges {
        // Each line passes within 2° of the direction to the vanishing point.
        let (du, dv) = (vp[0] - e.line_column * vp[2], vp[1] - e.line_row * vp[2]);
        let ang = (du - dv * e.line_slope)
            .abs()
            .atan2((du * e.line_slope + dv).abs());
        assert!(ang <= 2f64.to_radians() + 1e-9, "{e:?}");
    }
    // A known vanishing point gives the same edges as the estimated one.
    let opts = EdgeOptions {
        vertical: VerticalReference::VanishingPoint(vp),
        ..EdgeOptions::default()
    };
    let again = EdgeDetector::new(opts).unwrap().detect(&img, None).unwrap();
    assert_eq!(again.len(), edges.len());
    check_golden("edges_hypersim.json", &edges);
}

#[test]
fn facades_outdoor_image() {
    let img = load("deeplsd_example_facades.jpg");
    let edges = EdgeDetector::new(EdgeOptions::default())
        .unwrap()
        .detect(&img, None)
        .unwrap();
    println!("facades: {} edges", edges.len());
    assert!(edges.len() >= 15);
    check_golden("edges_facades.json", &edges);
}

#[test]
fn edges_and_options_round_trip_through_serde() {
    let img = load("deeplsd_example_facades.jpg");
    let opts = EdgeOptions {
        vertical: VerticalReference::VanishingPoint([1.0, 2.0, 0.5]),
        ..EdgeOptions::default()
    };
    let back: EdgeOptions = serde_json::from_str(&serde_json::to_string(&opts).unwrap()).unwrap();
    assert_eq!(back, opts);
    let edges = EdgeDetector::new(EdgeOptions::default())
        .unwrap()
        .detect(&img, None)
        .unwrap();
    let text = serde_json::to_string(&edges).unwrap();
    let back: Vec<VerticalEdge> = serde_json::from_str(&text).unwrap();
    // serde_json's default float parsing may differ from the original in the last ulp.
    assert_eq!(back.len(), edges.len());
    for (a, b) in back.iter().zip(&edges) {
        assert_eq!(a.polarity, b.polarity);
        assert_eq!(a.points, b.points);
        for (x, y) in [
            (a.column, b.column),
            (a.sigma_column, b.sigma_column),
            (a.line_slope, b.line_slope),
            (a.contrast, b.contrast),
            (a.rms_residual, b.rms_residual),
            (a.top[1], b.top[1]),
            (a.bottom[1], b.bottom[1]),
        ] {
            assert!((x - y).abs() <= 1e-12 * x.abs().max(1.0), "{x} vs {y}");
        }
    }
}
