//! Trinocular matching and triangulation on synthetic rig data: triangulated points within
//! their stated uncertainty (NEES), χ² of consistent triplets, correct matches in a scene
//! with many edges, and the end-to-end path from rendered images.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod edges_render;

use cps_spmodel::Location;
use cps_vision::camera::{Camera, SensorConstants};
use cps_vision::edges::{
    EdgeDetector, EdgeOptions, Polarity, RigView, TrinocularOptions, VerticalEdge,
    column_from_bearing, edge_ray_in_robot, match_trinocular, triangulate,
};
use edges_render::{Band, Scene};
use nalgebra::{Matrix3, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

fn camera() -> Camera {
    let sensor = SensorConstants {
        cx: 319.5,
        cy: 239.5,
        ..SensorConstants::default()
    };
    Camera::new(sensor, 6.0, 0.0, Matrix3::identity(), Vector3::zeros()).unwrap()
}

/// The CPS-like rig: three level cameras 0.2 m apart across the robot, 0.3 m ahead of its
/// origin, the outer ones toed in by 3°.
fn rig() -> [Location; 3] {
    [
        Location::new(0.3, 0.2, -3f64.to_radians()),
        Location::new(0.3, 0.0, 0.0),
        Location::new(0.3, -0.2, 3f64.to_radians()),
    ]
}

/// An edge at `column` with σ `sigma` (the rest of the fields are unused by the rays).
fn edge(column: f64, sigma: f64, polarity: Polarity) -> VerticalEdge {
    VerticalEdge {
        column,
        sigma_column: sigma,
        reference_row: 239.5,
        line_column: column,
        line_slope: 0.0,
        line_row: 239.5,
        line_cov: [sigma * sigma, 0.0, 0.0, 0.0],
        length: 100.0,
        top: [column, 190.0],
        bottom: [column, 290.0],
        pixel_top: [column, 190.0],
        pixel_bottom: [column, 290.0],
        contrast: 40.0,
        polarity,
        points: 100,
        rms_residual: 0.1,
    }
}

/// The true column of robot-frame point `p` in camera `x_rc`, if it is in view.
fn true_column(cam: &Camera, x_rc: &Location, p: &Vector2<f64>) -> Option<f64> {
    let q = x_rc.inverse_transform_point(p);
    if q.x <= 0.1 {
        return None;
    }
    let f = cam.focal_length_pixels().x;
    let u = column_from_bearing(q.y.atan2(q.x), cam.sensor.cx, f);
    (10.0..630.0).contains(&u).then_some(u)
}

#[test]
fn triangulated_points_are_within_their_uncertainty() {
    let cam = camera();
    let rig = rig();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let sigma_u = 0.15;
    let noise = Normal::new(0.0, sigma_u).unwrap();
    let (mut nees, mut chi2, mut n) = (0.0, 0.0, 0);
    while n < 400 {
        let p = Vector2::new(rng.random_range(1.0..8.0), rng.random_range(-3.0..3.0));
        let cols: Option<Vec<f64>> = rig.iter().map(|x| true_column(&cam, x, &p)).collect();
        let Some(cols) = cols else { continue };
        let rays: Vec<_> = cols
            .iter()
            .zip(&rig)
            .map(|(u, x)| {
                edge_ray_in_robot(
                    &edge(u + noise.sample(&mut rng), sigma_u, Polarity::DarkToLight),
                    &cam,
                    x,
                )
                .unwrap()
            })
            .collect();
        let t = triangulate(&rays).unwrap();
        let e = t.point - p;
        nees += (e.transpose() * t.cov.try_inverse().unwrap() * e)[(0, 0)];
        chi2 += t.chi2;
        assert_eq!(t.dof, 1);
        n += 1;
    }
    let (nees, chi2) = (nees / f64::from(n), chi2 / f64::from(n));
    // 95 % bands: χ²(800)/400 ∈ [1.81, 2.20]; χ²(400)/400 ∈ [0.87, 1.14].
    println!("triangulation NEES {nees:.3} (dim 2), mean χ² {chi2:.3} (dof 1), n {n}");
    assert!((1.81..=2.20).contains(&nees), "NEES {nees}");
    assert!((0.87..=1.14).contains(&chi2), "χ² {chi2}");
}

#[test]
fn matching_recovers_the_true_triplets() {
    let cam = camera();
    let rig = rig();
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let sigma_u = 0.15;
    let noise = Normal::new(0.0, sigma_u).unwrap();
    let mut total = 0;
    let mut correct = 0;
    let mut wrong = 0;
    for _scene in 0..10 {
        // 12 points in view of all three cameras, random polarity.
        let mut pts = Vec::new();
        while pts.len() < 12 {
            let p = Vector2::new(rng.random_range(1.5..7.0), rng.random_range(-2.5..2.5));
            if rig.iter().all(|x| true_column(&cam, x, &p).is_some()) {
                pts.push((
                    p,
                    if rng.random_bool(0.5) {
                        Polarity::DarkToLight
                    } else {
                        Polarity::LightToDark
                    },
                ));
            }
        }
        // Each camera lists its edges in a shuffled order.
        let mut views: Vec<Vec<(usize, VerticalEdge)>> = Vec::new();
        for x in &rig {
            let mut v: Vec<(usize, VerticalEdge)> = pts
                .iter()
                .enumerate()
                .map(|(k, (p, pol))| {
                    (
                        k,
                        edge(
                            true_column(&cam, x, p).unwrap() + noise.sample(&mut rng),
                            sigma_u,
                            *pol,
                        ),
                    )
                })
                .collect();
            for i in (1..v.len()).rev() {
                v.swap(i, rng.random_range(0..=i));
            }
            views.push(v);
        }
        let edges: Vec<Vec<VerticalEdge>> = views
            .iter()
            .map(|v| v.iter().map(|(_, e)| e.clone()).collect())
            .collect();
        let rv = |i: usize| RigView {
            edges: &edges[i],
            camera: &cam,
            x_rc: rig[i],
        };
        let m = match_trinocular([rv(0), rv(1), rv(2)], &TrinocularOptions::default()).unwrap();
        total += pts.len();
        for t in &m {
            let ids: Vec<usize> = (0..3).map(|v| views[v][t.edges[v]].0).collect();
            if ids[0] == ids[1] && ids[1] == ids[2] {
                correct += 1;
                let e = t.triangulation.point - pts[ids[0]].0;
                assert!(e.norm() < 0.5, "{e}");
            } else {
                wrong += 1;
            }
        }
    }
    println!("trinocular matching: {correct} correct, {wrong} wrong of {total}");
    // α = 0.05 rejects 5 % of the true triplets; ambiguous look-alikes take a few more.
    assert!(correct as f64 >= 0.85 * total as f64, "{correct}/{total}");
    assert!(wrong as f64 <= 0.05 * total as f64, "{wrong}");
}

#[test]
fn rendered_trinocular_set_end_to_end() {
    // Door frames (bands in the world: vertical strips at known 2D points) rendered by each
    // camera as columns, then detected, matched and triangulated.
    let cam = camera();
    let rig = rig();
    let posts = [
        Vector2::new(3.0, 0.8),
        Vector2::new(4.0, -0.5),
        Vector2::new(2.5, -1.2),
        Vector2::new(5.0, 0.1),
    ];
    let widths = [0.10, 0.06, 0.12, 0.08]; // m, across the line of sight
    let mut det = EdgeDetector::new(EdgeOptions::default()).unwrap();
    let mut edges = Vec::new();
    for (i, x) in rig.iter().enumerate() {
        let mut s = Scene::new(640, 480, 100.0);
        s.blur = 0.8;
        s.noise = 2.0;
        s.noise_seed = i as u64;
        for (p, w) in posts.iter().zip(widths) {
            // The post's two sides as seen from this camera (sides offset along the robot's y).
            let a = true_column(&cam, x, &(p + Vector2::new(0.0, w / 2.0))).unwrap();
            let b = true_column(&cam, x, &(p - Vector2::new(0.0, w / 2.0))).unwrap();
            s.bands.push(Band {
                u_left: a.min(b),
                u_right: a.max(b),
                v_top: 60.5,
                v_bottom: 420.5,
                delta: 80.0,
            });
        }
        edges.push(det.detect(&s.render(), Some(&cam)).unwrap());
    }
    assert!(
        edges.iter().all(|e| e.len() == 8),
        "{:?}",
        edges.iter().map(Vec::len).collect::<Vec<_>>()
    );
    let rv = |i: usize| RigView {
        edges: &edges[i],
        camera: &cam,
        x_rc: rig[i],
    };
    let m = match_trinocular([rv(0), rv(1), rv(2)], &TrinocularOptions::default()).unwrap();
    assert_eq!(m.len(), 8, "{m:?}");
    for (p, w) in posts.iter().zip(widths) {
        for side in [w / 2.0, -w / 2.0] {
            let truth = p + Vector2::new(0.0, side);
            let t = m
                .iter()
                .map(|t| &t.triangulation)
                .min_by(|a, b| {
                    (a.point - truth)
                        .norm()
                        .total_cmp(&(b.point - truth).norm())
                })
                .unwrap();
            let e = t.point - truth;
            let d2 = (e.transpose() * t.cov.try_inverse().unwrap() * e)[(0, 0)];
            // Within the 99.9 % ellipse (χ²₂ = 13.8) and a few cm.
            assert!(d2 < 13.8 && e.norm() < 0.05, "{truth}: {e} (d² {d2})");
        }
    }
}
