//! Vertical edges on rendered images with known edges: recall, column accuracy, honest σ
//! (NEES), thin strips, edges bent by radial distortion, and no edges from horizontal or
//! slanted structures.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod edges_render;

use cps_vision::camera::{Camera, SensorConstants};
use cps_vision::edges::{EdgeDetector, EdgeOptions, Polarity, VerticalEdge};
use edges_render::{Band, Bar, Scene, TrueEdge, random_scene};
use nalgebra::{Matrix3, Point2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn sign(p: Polarity) -> f64 {
    p.sign()
}

/// Matches detections to true edges: same polarity, column within 1 px, rows overlapping
/// at least half of the shorter. Returns for each true edge the matched detection.
fn match_edges(truth: &[TrueEdge], found: &[VerticalEdge], height: f64) -> Vec<Option<usize>> {
    truth
        .iter()
        .map(|t| {
            let (t0, t1) = (t.v_top.max(0.0), t.v_bottom.min(height - 1.0));
            found
                .iter()
                .enumerate()
                .filter(|(_, e)| {
                    let ov = e.bottom[1].min(t1) - e.top[1].max(t0);
                    (sign(e.polarity) - t.sign).abs() < 0.5
                        && (e.column - t.u).abs() <= 1.0
                        && ov >= 0.5 * (t1 - t0).min(e.length)
                })
                .min_by(|a, b| {
                    (a.1.column - t.u)
                        .abs()
                        .total_cmp(&(b.1.column - t.u).abs())
                })
                .map(|(k, _)| k)
        })
        .collect()
}

fn visible_length(t: &TrueEdge, height: f64) -> f64 {
    t.v_bottom.min(height - 1.0) - t.v_top.max(0.0)
}

#[derive(Default, Debug)]
struct Tally {
    truths: usize,
    found: usize,
    sq_err: f64,
    nees: f64,
    thin_truths: usize,
    thin_found: usize,
    detections: usize,
    unmatched: usize,
}

impl Tally {
    fn recall(&self) -> f64 {
        self.found as f64 / self.truths.max(1) as f64
    }
    fn rms(&self) -> f64 {
        (self.sq_err / self.found.max(1) as f64).sqrt()
    }
    fn nees(&self) -> f64 {
        self.nees / self.found.max(1) as f64
    }
    fn thin_recall(&self) -> f64 {
        self.thin_found as f64 / self.thin_truths.max(1) as f64
    }
}

/// Scores the detections against the scene's true edges (contrast ≥ 20, visible length
/// ≥ 40 px). Detections matching no true edge are counted as `unmatched`.
fn score(scene: &Scene, found: &[VerticalEdge], tally: &mut Tally) {
    let h = f64::from(scene.height);
    let all = scene.true_edges();
    let truth: Vec<TrueEdge> = all
        .iter()
        .copied()
        .filter(|t| visible_length(t, h) >= 40.0 && t.contrast >= 20.0)
        .filter(|t| t.u > 4.0 && t.u < f64::from(scene.width) - 5.0)
        .collect();
    let thin: Vec<bool> = truth
        .iter()
        .map(|t| {
            scene.bands.iter().any(|b| {
                b.u_right - b.u_left < 5.0
                    && ((b.u_left - t.u).abs() < 1e-9 || (b.u_right - t.u).abs() < 1e-9)
            })
        })
        .collect();
    let m = match_edges(&truth, found, h);
    for (k, (t, mk)) in truth.iter().zip(&m).enumerate() {
        tally.truths += 1;
        tally.thin_truths += usize::from(thin[k]);
        if let Some(i) = mk {
            let e = &found[*i];
            let err = e.column - t.u;
            tally.found += 1;
            tally.thin_found += usize::from(thin[k]);
            tally.sq_err += err * err;
            tally.nees += (err / e.sigma_column).powi(2);
        }
    }
    // Detections that are no side of any band (also short or out-of-test ones).
    tally.detections += found.len();
    tally.unmatched += found
        .iter()
        .filter(|e| !all.iter().any(|t| (e.column - t.u).abs() <= 1.5))
        .count();
}

#[test]
fn single_step_is_found_at_sub_pixel_accuracy() {
    let mut s = Scene::new(120, 100, 80.0);
    s.bands.push(Band {
        u_left: 40.3,
        u_right: 200.0,
        v_top: -1.0,
        v_bottom: 101.0,
        delta: 60.0,
    });
    let img = s.render();
    let mut det = EdgeDetector::new(EdgeOptions::default()).unwrap();
    let e = det.detect(&img, None).unwrap();
    assert_eq!(e.len(), 1, "{e:?}");
    assert!((e[0].column - 40.3).abs() < 0.02, "{}", e[0].column);
    assert_eq!(e[0].polarity, Polarity::DarkToLight);
    assert!((e[0].contrast - 60.0).abs() < 3.0, "{}", e[0].contrast);
    assert!(e[0].length > 90.0);
}

#[test]
fn recall_accuracy_and_sigma_on_random_scenes() {
    let mut det = EdgeDetector::new(EdgeOptions::default()).unwrap();
    let mut tally = Tally::default();
    for seed in 0..8 {
        let scene = random_scene(seed, 640, 480);
        let found = det.detect(&scene.render(), None).unwrap();
        score(&scene, &found, &mut tally);
    }
    println!(
        "{tally:?}\nrecall {:.3}, column RMS {:.3} px, NEES {:.2}, thin-strip recall {:.3}",
        tally.recall(),
        tally.rms(),
        tally.nees(),
        tally.thin_recall()
    );
    assert!(tally.truths > 150, "{}", tally.truths);
    assert!(tally.recall() >= 0.95, "recall {}", tally.recall());
    assert!(
        tally.thin_recall() >= 0.95,
        "thin-strip recall {}",
        tally.thin_recall()
    );
    assert!(tally.rms() <= 0.25, "rms {}", tally.rms());
    // Nothing comes from the horizontal bands and slanted bars between the frames.
    assert_eq!(tally.unmatched, 0, "{tally:?}");
}

/// Harder imaging: more noise, more blur, weaker contrasts near the 20-level limit.
#[test]
fn recall_at_the_contrast_limit_with_noise() {
    let mut det = EdgeDetector::new(EdgeOptions::default()).unwrap();
    let mut tally = Tally::default();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for seed in 0..3 {
        let mut scene = Scene::new(640, 240, 120.0);
        scene.noise = 4.0;
        scene.blur = 1.0;
        scene.texture = 6.0;
        scene.noise_seed = 100 + seed;
        scene.texture_seed = 200 + seed;
        let mut u = 10.0;
        while u < 600.0 {
            let wdt = if rng.random_bool(0.4) {
                rng.random_range(3.0..4.0)
            } else {
                rng.random_range(8.0..25.0)
            };
            let delta =
                if rng.random_bool(0.5) { 20.0 } else { -20.0 } * rng.random_range(1.0..1.3);
            let len: f64 = rng.random_range(40.0..230.0);
            let top: f64 = rng.random_range(0.0..(235.0 - len));
            let top = top.floor() + 0.5;
            scene.bands.push(Band {
                u_left: u,
                u_right: u + wdt,
                v_top: top,
                v_bottom: top + len,
                delta,
            });
            u += wdt + rng.random_range(10.0..20.0);
        }
        let found = det.detect(&scene.render(), None).unwrap();
        score(&scene, &found, &mut tally);
    }
    println!(
        "contrast 20–26, noise σ 4, blur 1: {tally:?}\nrecall {:.3}, RMS {:.3} px, NEES {:.2}, thin {:.3}",
        tally.recall(),
        tally.rms(),
        tally.nees(),
        tally.thin_recall()
    );
    assert!(tally.recall() >= 0.95, "recall {}", tally.recall());
    assert!(tally.rms() <= 0.25, "rms {}", tally.rms());
}

/// Monte Carlo: the reported σ of the column matches the errors. 300 single edges with
/// random sub-pixel position, contrast, length and noise; the mean NEES must lie in the
/// 95 % band of χ²(300)/300.
#[test]
fn column_sigma_is_consistent_nees() {
    let mut det = EdgeDetector::new(EdgeOptions::default()).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let n = 300;
    let mut nees = 0.0;
    let mut sq = 0.0;
    for k in 0..n {
        let len: f64 = rng.random_range(40.0..200.0);
        let mut s = Scene::new(48, (len as u32) + 20, rng.random_range(60.0..160.0));
        let u = 24.0 + rng.random_range(-0.5..0.5);
        s.bands.push(Band {
            u_left: u,
            u_right: 100.0,
            v_top: 9.5,
            v_bottom: 9.5 + len,
            delta: if rng.random_bool(0.5) { 1.0 } else { -1.0 } * rng.random_range(20.0..60.0),
        });
        s.noise = rng.random_range(2.0..6.0);
        s.blur = rng.random_range(0.5..1.2);
        s.noise_seed = 1000 + k;
        let found = det.detect(&s.render(), None).unwrap();
        let e = found
            .iter()
            .find(|e| (e.column - u).abs() < 1.0)
            .unwrap_or_else(|| panic!("trial {k}: no edge at {u}: {found:?}"));
        let err = e.column - u;
        sq += err * err;
        nees += (err / e.sigma_column).powi(2);
    }
    let mean = nees / n as f64;
    // χ²(300) 2.5 % and 97.5 % quantiles: 253.9, 349.9.
    println!(
        "column NEES {mean:.3}, RMS {:.4} px over {n} edges",
        (sq / n as f64).sqrt()
    );
    assert!(
        (253.9 / 300.0..=349.9 / 300.0).contains(&mean),
        "NEES {mean}"
    );
}

/// Two edges 3–4 px apart (both sides of a thin strip) are both found, at their columns.
#[test]
fn thin_strip_gives_two_edges() {
    let mut det = EdgeDetector::new(EdgeOptions::default()).unwrap();
    for (k, w) in [3.0, 3.3, 3.6, 4.0].into_iter().enumerate() {
        let mut s = Scene::new(64, 120, 140.0);
        s.bands.push(Band {
            u_left: 30.2,
            u_right: 30.2 + w,
            v_top: 9.5,
            v_bottom: 110.5,
            delta: -50.0,
        });
        s.blur = 0.7;
        s.noise = 2.0;
        s.noise_seed = k as u64;
        let e = det.detect(&s.render(), None).unwrap();
        assert_eq!(e.len(), 2, "width {w}: {e:?}");
        assert_eq!(e[0].polarity, Polarity::LightToDark);
        assert_eq!(e[1].polarity, Polarity::DarkToLight);
        assert!((e[0].column - 30.2).abs() < 0.2, "{w}: {}", e[0].column);
        assert!((e[1].column - 30.2 - w).abs() < 0.2, "{w}: {}", e[1].column);
    }
}

/// A camera whose κ1 bends image verticals near the border by 1–2 px.
fn distorting_camera() -> Camera {
    let sensor = SensorConstants {
        cx: 319.5,
        cy: 239.5,
        ..SensorConstants::default()
    };
    Camera::new(sensor, 8.0, 2.0e-4, Matrix3::identity(), Vector3::zeros()).unwrap()
}

#[test]
fn edges_bent_by_distortion_are_found_straight_after_undistortion() {
    let cam = distorting_camera();
    let undistort = |u: f64, v: f64| {
        let p = cam.undistort_pixel(&Point2::new(u, v));
        (p.x, p.y)
    };
    // Full-height edges near both borders (in undistorted coordinates).
    let mut s = Scene::new(640, 480, 100.0);
    for (k, u) in [14.0, 30.5, 52.25, 590.0, 606.5, 622.75]
        .into_iter()
        .enumerate()
    {
        let delta = if k % 2 == 0 { 60.0 } else { -45.0 };
        s.bands.push(Band {
            u_left: u,
            u_right: u + 6.0,
            v_top: -40.0,
            v_bottom: 520.0,
            delta,
        });
    }
    s.blur = 0.7;
    s.noise = 2.0;
    let img = s.render_with(&undistort);
    // How much the raw image bends them: distorted column at the top row vs the middle row.
    let bend = |uu: f64| {
        let d0 = cam.distort_pixel(&Point2::new(uu, 0.0)).unwrap();
        let d1 = cam.distort_pixel(&Point2::new(uu, 239.5)).unwrap();
        (d0.x - d1.x).abs()
    };
    let b = bend(14.0);
    assert!((1.0..=2.5).contains(&b), "bend {b} px");
    let mut det = EdgeDetector::new(EdgeOptions::default()).unwrap();
    let found = det.detect(&img, Some(&cam)).unwrap();
    let mut tally = Tally::default();
    score(&s, &found, &mut tally);
    println!(
        "distortion (bend {b:.2} px): {tally:?}, RMS {:.3}",
        tally.rms()
    );
    assert!(tally.recall() >= 0.95, "{tally:?}");
    assert!(tally.rms() <= 0.25, "{tally:?}");
    for e in &found {
        assert!(e.length > 350.0, "edge broken by the bend: {e:?}");
        assert!(
            e.line_slope.abs() < 0.002,
            "not straight after undistortion: {e:?}"
        );
    }
    // Without the camera the same edges are bent: their fits leave larger residuals.
    let raw = det.detect(&img, None).unwrap();
    let rms_raw = raw.iter().map(|e| e.rms_residual).fold(0.0, f64::max);
    let rms_und = found.iter().map(|e| e.rms_residual).fold(0.0, f64::max);
    assert!(
        rms_raw > 2.0 * rms_und,
        "raw {rms_raw} undistorted {rms_und}"
    );
}

#[test]
fn horizontal_and_slanted_structures_give_no_edges() {
    let mut s = Scene::new(320, 240, 110.0);
    // Horizontal bands, a 45° bar, a 30°-from-vertical bar, a 15°-from-vertical bar.
    s.bars.push(Bar {
        a: [10.0, 30.0],
        b: [300.0, 30.0],
        width: 8.0,
        delta: 70.0,
    });
    s.bars.push(Bar {
        a: [10.0, 200.0],
        b: [300.0, 200.0],
        width: 3.0,
        delta: -60.0,
    });
    s.bars.push(Bar {
        a: [20.0, 60.0],
        b: [120.0, 160.0],
        width: 6.0,
        delta: 70.0,
    });
    s.bars.push(Bar {
        a: [150.0, 50.0],
        b: [150.0 + 150.0 * 30f64.to_radians().tan(), 190.0],
        width: 5.0,
        delta: -70.0,
    });
    s.bars.push(Bar {
        a: [250.0, 50.0],
        b: [250.0 + 140.0 * 15f64.to_radians().tan(), 190.0],
        width: 5.0,
        delta: 70.0,
    });
    s.blur = 0.7;
    s.noise = 2.0;
    s.texture = 4.0;
    let mut det = EdgeDetector::new(EdgeOptions::default()).unwrap();
    let e = det.detect(&s.render(), None).unwrap();
    assert!(e.is_empty(), "{e:?}");
    // A vertical bar among them is found (the detector is not simply blind here).
    s.bars.push(Bar {
        a: [200.0, 40.0],
        b: [200.0, 190.0],
        width: 6.0,
        delta: 60.0,
    });
    let e = det.detect(&s.render(), None).unwrap();
    assert_eq!(e.len(), 2, "{e:?}");
}
