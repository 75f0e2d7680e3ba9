//! Inputs found by the fuzz targets (`fuzz/`, see `docs/fuzzing.md`), kept as regression
//! tests: each file of `data/fuzz-regressions/` whose name starts with `image_edges-` or
//! `chessboard-` goes through decoding and the detector, which must return (not panic)
//! and keep the documented ranges of its output.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use cps_vision::edges::{EdgeOptions, detect_vertical_edges, to_gray};
use cps_vision::target::{ChessboardOptions, ChessboardTarget, detect_chessboard};

const DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/fuzz-regressions");

fn inputs(prefix: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(Path::new(DIR))
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with(prefix))
        })
        .collect();
    v.sort();
    v
}

fn gray(p: &Path) -> Option<image::GrayImage> {
    let img = image::load_from_memory(&std::fs::read(p).unwrap()).ok()?;
    Some(to_gray(&img).unwrap().into_owned())
}

/// `image_edges-zero-contrast.jpg`: a mutated JPEG of the rendered chessboard seed; the
/// detector returned an edge of 24 points with `contrast` 0 (documented as > 0 then; the
/// documentation now says ≥ 0).
#[test]
fn image_edges_inputs_keep_the_output_ranges() {
    let files = inputs("image_edges-");
    assert!(!files.is_empty());
    for f in files {
        let Some(g) = gray(&f) else { continue };
        let (w, h) = (f64::from(g.width()), f64::from(g.height()));
        let edges = detect_vertical_edges(&g, None, &EdgeOptions::default()).unwrap();
        for e in &edges {
            let all = [
                e.column,
                e.sigma_column,
                e.reference_row,
                e.line_column,
                e.line_slope,
                e.line_row,
                e.length,
                e.contrast,
                e.rms_residual,
            ];
            assert!(all.iter().all(|v| v.is_finite()), "{}: {e:?}", f.display());
            assert!(e.contrast >= 0.0 && e.sigma_column >= 0.0 && e.points >= 2);
            for p in [e.pixel_top, e.pixel_bottom] {
                assert!((-1.0..=w).contains(&p[0]) && (-1.0..=h).contains(&p[1]));
            }
        }
    }
}

#[test]
fn chessboard_inputs_return() {
    for f in inputs("chessboard-") {
        let Some(g) = gray(&f) else { continue };
        for (c, r) in [(9, 6), (5, 4)] {
            let t = ChessboardTarget::new(c, r, 1.0).unwrap();
            if let Ok(d) = detect_chessboard(&g, &t, &ChessboardOptions::default()) {
                assert_eq!(d.image_points.len(), c * r);
            }
        }
    }
}
