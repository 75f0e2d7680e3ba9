//! Vertical edges from tilted and rolled cameras (0–10°) with exact truth: the random indoor
//! scenes of the level tests, rendered as a camera rotated about its optical centre sees
//! them (the rotated image is the level one through the homography `K R K⁻¹`, which the
//! renderer applies per pixel), detected with `VerticalReference::Estimate` (vanishing
//! point from the image) and turned into rays with `edge_ray_tilted` against the true
//! bearings of the vertical planes.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod edges_render;

use cps_vision::camera::{Camera, SensorConstants};
use cps_vision::edges::{
    EdgeDetector, EdgeOptions, VerticalEdge, VerticalReference, edge_ray_tilted,
};
use edges_render::{Scene, random_scene};
use nalgebra::{Matrix3, Rotation3, Vector3};

const W: u32 = 640;
const H: u32 = 480;
const F_PX: f64 = 500.0;
const U0: f64 = 319.5;
const V0: f64 = 239.5;

fn k() -> Matrix3<f64> {
    Matrix3::new(F_PX, 0.0, U0, 0.0, F_PX, V0, 0.0, 0.0, 1.0)
}

/// Level camera frame → tilted camera frame: pitch `tilt` about x, then roll about z.
fn rotation(tilt_deg: f64, roll_deg: f64) -> Matrix3<f64> {
    (Rotation3::from_axis_angle(&Vector3::z_axis(), roll_deg.to_radians())
        * Rotation3::from_axis_angle(&Vector3::x_axis(), tilt_deg.to_radians()))
    .into_inner()
}

fn apply(h: &Matrix3<f64>, u: f64, v: f64) -> (f64, f64) {
    let p = h * Vector3::new(u, v, 1.0);
    (p.x / p.z, p.y / p.z)
}

/// A true edge in the tilted image: the image of a level column `u` over rows
/// `[v_top, v_bottom]`, clipped to the image; `(a, b)` its visible endpoints.
struct Truth {
    a: (f64, f64),
    b: (f64, f64),
    sign: f64,
    contrast: f64,
    /// Bearing of its vertical plane (rad) in the levelled camera frame.
    theta: f64,
}

impl Truth {
    fn length(&self) -> f64 {
        (self.b.0 - self.a.0).hypot(self.b.1 - self.a.1)
    }
    /// Column of the true line at row `v`.
    fn column_at(&self, v: f64) -> f64 {
        self.a.0 + (self.b.0 - self.a.0) * (v - self.a.1) / (self.b.1 - self.a.1)
    }
}

fn truths(scene: &Scene, to_tilted: &Matrix3<f64>) -> Vec<Truth> {
    let mut out = Vec::new();
    for t in scene.true_edges() {
        let inside = |(u, v): (f64, f64)| {
            (4.0..f64::from(W) - 5.0).contains(&u) && (0.0..f64::from(H) - 1.0).contains(&v)
        };
        let n = 400;
        let pts: Vec<(f64, f64)> = (0..=n)
            .map(|i| {
                let v = t.v_top + (t.v_bottom - t.v_top) * f64::from(i) / f64::from(n);
                apply(to_tilted, t.u, v)
            })
            .filter(|p| inside(*p))
            .collect();
        if pts.len() < 2 {
            continue;
        }
        let (a, b) = (pts[0], pts[pts.len() - 1]);
        let (a, b) = if a.1 <= b.1 { (a, b) } else { (b, a) };
        out.push(Truth {
            a,
            b,
            sign: t.sign,
            contrast: t.contrast,
            theta: ((U0 - t.u) / F_PX).atan(),
        });
    }
    out
}

#[derive(Default, Debug)]
struct Tally {
    truths: usize,
    found: usize,
    sq_err: f64,
    detections: usize,
    unmatched: usize,
    ray_sq: f64,
    ray_nees: f64,
}

fn matches(t: &Truth, e: &VerticalEdge, tol: f64) -> bool {
    let (t0, t1) = (t.a.1, t.b.1);
    let ov = e.bottom[1].min(t1) - e.top[1].max(t0);
    let dir_t = (t.b.0 - t.a.0) / (t.b.1 - t.a.1);
    (e.polarity.sign() - t.sign).abs() < 0.5
        && (e.line_column - t.column_at(e.line_row)).abs() <= tol
        && (dir_t.atan() - e.line_slope.atan()).abs() <= 1f64.to_radians()
        && ov >= 0.5 * (t1 - t0).min(e.length)
}

fn score(
    scene: &Scene,
    to_tilted: &Matrix3<f64>,
    found: &[VerticalEdge],
    vp: &[f64; 3],
    cam: &Camera,
    tally: &mut Tally,
) {
    let all = truths(scene, to_tilted);
    for t in all
        .iter()
        .filter(|t| t.length() >= 40.0 && t.contrast >= 20.0)
    {
        tally.truths += 1;
        let best = found.iter().filter(|e| matches(t, e, 1.0)).min_by(|x, y| {
            (x.line_column - t.column_at(x.line_row))
                .abs()
                .total_cmp(&(y.line_column - t.column_at(y.line_row)).abs())
        });
        if let Some(e) = best {
            let err = e.line_column - t.column_at(e.line_row);
            tally.found += 1;
            tally.sq_err += err * err;
            let ray = edge_ray_tilted(e, cam, vp).unwrap();
            let d = ray.loc.phi - t.theta;
            tally.ray_sq += d * d;
            tally.ray_nees += d * d / ray.cov[(1, 1)];
        }
    }
    tally.detections += found.len();
    tally.unmatched += found
        .iter()
        .filter(|e| !all.iter().any(|t| matches(t, e, 1.5)))
        .count();
}

#[test]
fn tilted_and_rolled_cameras_with_an_estimated_vanishing_point() {
    let sensor = SensorConstants::new(640.0, 640.0, 0.01, 0.01, U0, V0, 1.0).unwrap();
    let cam = Camera::new(sensor, 5.0, 0.0, Matrix3::identity(), Vector3::zeros()).unwrap();
    let mut det = EdgeDetector::new(EdgeOptions {
        vertical: VerticalReference::Estimate,
        ..EdgeOptions::default()
    })
    .unwrap();
    let configs = [
        (0.0, 0.0),
        (10.0, 0.0),
        (0.0, 10.0),
        (5.0, 5.0),
        (-7.5, 2.5),
        (2.5, -7.5),
        (10.0, 10.0),
        (-10.0, -5.0),
    ];
    let mut tally = Tally::default();
    let mut worst_vp = 0.0f64;
    for (i, &(tilt, roll)) in configs.iter().enumerate() {
        let r = rotation(tilt, roll);
        let kk = k();
        let to_tilted = kk * r * kk.try_inverse().unwrap();
        let to_level = to_tilted.try_inverse().unwrap();
        for seed in [1u64, 2] {
            let scene = random_scene(100 * i as u64 + seed, W, H);
            let img = scene.render_with(&|u, v| apply(&to_level, u, v));
            let found = det.detect(&img, None).unwrap();
            let vp = det.vanishing_point().unwrap();
            // the true vertical vanishing point: K R (0, −1, 0)
            let truth_vp = kk * r * Vector3::new(0.0, -1.0, 0.0);
            let ang = {
                let a = kk.try_inverse().unwrap() * Vector3::from(vp);
                let b = kk.try_inverse().unwrap() * truth_vp;
                (a.normalize().dot(&b.normalize())).abs().min(1.0).acos()
            };
            worst_vp = worst_vp.max(ang);
            score(&scene, &to_tilted, &found, &vp, &cam, &mut tally);
        }
    }
    let recall = tally.found as f64 / tally.truths as f64;
    let precision = 1.0 - tally.unmatched as f64 / tally.detections as f64;
    let rms = (tally.sq_err / tally.found as f64).sqrt();
    let ray_rms = (tally.ray_sq / tally.found as f64).sqrt();
    let ray_nees = tally.ray_nees / tally.found as f64;
    eprintln!(
        "tilted/rolled 0–10°: {} true edges, recall {recall:.3}, precision {precision:.3} \
         ({} of {} detections unmatched), column RMS {rms:.3} px, worst vanishing-point \
         direction error {:.3}°, bearing RMS {:.2e} rad, bearing NEES {ray_nees:.2}",
        tally.truths,
        tally.unmatched,
        tally.detections,
        worst_vp.to_degrees(),
        ray_rms,
    );
    assert!(tally.truths > 200, "{}", tally.truths);
    assert!(recall >= 0.95, "recall {recall}");
    assert!(precision >= 0.99, "precision {precision}");
    assert!(rms <= 0.25, "RMS {rms}");
    assert!(
        worst_vp.to_degrees() < 0.5,
        "vanishing point off by {worst_vp}"
    );
    // the tilted ray model: bearings of the vertical planes to their σ
    assert!(ray_rms < 5e-4, "bearing RMS {ray_rms}");
    assert!(ray_nees < 10.0, "bearing NEES {ray_nees}");
}

#[test]
fn a_known_vanishing_point_gives_the_same_edges_as_the_estimate() {
    let kk = k();
    let r = rotation(6.0, -4.0);
    let to_tilted = kk * r * kk.try_inverse().unwrap();
    let to_level = to_tilted.try_inverse().unwrap();
    let scene = random_scene(77, W, H);
    let img = scene.render_with(&|u, v| apply(&to_level, u, v));
    let vp = kk * r * Vector3::new(0.0, -1.0, 0.0);
    let mut known = EdgeDetector::new(EdgeOptions {
        vertical: VerticalReference::VanishingPoint([vp.x, vp.y, vp.z]),
        ..EdgeOptions::default()
    })
    .unwrap();
    let mut est = EdgeDetector::new(EdgeOptions {
        vertical: VerticalReference::Estimate,
        ..EdgeOptions::default()
    })
    .unwrap();
    let mut level = EdgeDetector::new(EdgeOptions::default()).unwrap();
    let a = known.detect(&img, None).unwrap();
    let b = est.detect(&img, None).unwrap();
    let c = level.detect(&img, None).unwrap();
    assert!(a.len().abs_diff(b.len()) <= 1, "{} vs {}", a.len(), b.len());
    // the level assumption loses most of them, and says so
    assert!(c.len() * 2 < a.len(), "level {} vs {}", c.len(), a.len());
    assert!(level.leaning_lines() > c.len(), "{}", level.leaning_lines());
}
