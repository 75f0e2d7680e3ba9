//! Projection rays from vertical edges: the bearing convention, σθ against a numerical
//! derivative and against Monte Carlo errors (NEES), rays in the robot frame, and the
//! pairing of a ray with the map point it sees.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod edges_render;

use approx::assert_abs_diff_eq;
use cps_spmodel::{EntityKind, Location, Pairing, UncertainLocation, numerical_jacobian};
use cps_vision::camera::{Camera, SensorConstants};
use cps_vision::edges::{
    EdgeDetector, EdgeOptions, bearing_from_column, column_from_bearing, edge_ray,
    edge_ray_in_robot, ray_from_column, ray_in_robot_uncertain,
};
use edges_render::{Band, Scene};
use nalgebra::{DMatrix, DVector, Matrix3, Point2, Point3, Vector3};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn camera(kappa1: f64) -> Camera {
    let sensor = SensorConstants {
        cx: 319.5,
        cy: 239.5,
        ..SensorConstants::default()
    };
    Camera::new(sensor, 8.0, kappa1, Matrix3::identity(), Vector3::zeros()).unwrap()
}

#[test]
fn bearing_convention_matches_the_camera_projection() {
    // A point to the left of the optical axis (x_c < 0 in Tsai's frame, y > 0 in the 2D
    // frame) has a positive (counter-clockwise) bearing.
    let cam = camera(0.0);
    let f = cam.focal_length_pixels().x;
    for (xc, zc) in [
        (-500.0, 2000.0),
        (300.0, 1500.0),
        (0.0, 1000.0),
        (-1200.0, 900.0),
    ] {
        let px = cam
            .project_camera_point(&Point3::new(xc, 100.0, zc))
            .unwrap();
        let (theta, _) = bearing_from_column(px.x, 0.1, cam.sensor.cx, f);
        // 2D frame: x forward = z_c, y left = −x_c.
        assert_abs_diff_eq!(theta, (-xc).atan2(zc), epsilon = 1e-12);
        assert_abs_diff_eq!(
            column_from_bearing(theta, cam.sensor.cx, f),
            px.x,
            epsilon = 1e-9
        );
    }
}

proptest! {
    #[test]
    fn column_and_bearing_are_inverse(u in -200.0f64..840.0, f in 200.0f64..2000.0, u0 in 250.0f64..390.0) {
        let (t, _) = bearing_from_column(u, 0.0, u0, f);
        prop_assert!((column_from_bearing(t, u0, f) - u).abs() < 1e-9);
    }

    #[test]
    fn sigma_theta_is_the_derivative_times_sigma_u(u in 0.0f64..640.0, s in 0.01f64..2.0, f in 200.0f64..2000.0) {
        let (_, st) = bearing_from_column(u, s, 320.0, f);
        let j = numerical_jacobian(
            |x| DVector::from_element(1, bearing_from_column(x[0], 0.0, 320.0, f).0),
            &DVector::from_element(1, u),
            1e-4,
        );
        prop_assert!((st - j[(0, 0)].abs() * s).abs() < 1e-9 * st.max(1e-9) + 1e-12);
    }
}

#[test]
fn ray_entity_in_camera_and_robot_frames() {
    let cam = camera(0.0);
    let f = cam.focal_length_pixels().x;
    let ray = ray_from_column(250.0, 0.2, cam.sensor.cx, f, 0.0).unwrap();
    assert_eq!(ray.kind, EntityKind::Edge);
    assert_abs_diff_eq!(ray.loc.x, 0.0);
    assert_abs_diff_eq!(ray.loc.phi, (69.5f64 / f).atan(), epsilon = 1e-12);
    assert_abs_diff_eq!(ray.cov[(0, 0)], 0.0);
    let st = 0.2 * f / (f * f + 69.5 * 69.5);
    assert_abs_diff_eq!(ray.cov[(1, 1)], st * st, epsilon = 1e-15);
    // In the robot frame: x_RE = x_RC ⊕ x_CE, covariance unchanged.
    let x_rc = Location::new(0.1, 0.25, 0.3);
    let r = ray.in_reference(&x_rc);
    let want = x_rc.compose(&ray.loc);
    assert!(r.loc.distance(&want) < 1e-12);
    assert_eq!(r.cov, ray.cov);
    // Uncertain camera location: the covariance grows by the reference change.
    let c_rc = DMatrix::from_diagonal(&DVector::from_vec(vec![1e-4, 1e-4, 1e-5]));
    let l_rc = UncertainLocation::centered(x_rc, EntityKind::Robot, c_rc).unwrap();
    let ru = ray_in_robot_uncertain(&ray, &l_rc).unwrap();
    assert!(ru.loc.distance(&want) < 1e-12);
    assert!(ru.cov[(1, 1)] > ray.cov[(1, 1)] && ru.cov[(0, 0)] > 0.0);
}

#[test]
fn ray_from_a_detected_edge_passes_through_the_world_point() {
    // A vertical edge 3 m ahead and 0.4 m to the left of the camera, rendered through a
    // distorting lens; its ray paired with the true point gives f ≈ 0 within σ.
    let cam = camera(2e-4);
    let f = cam.focal_length_pixels().x;
    let (xc, zc) = (-400.0, 3000.0); // mm, Tsai camera frame
    let u_true = cam.sensor.cx + f * xc / zc; // undistorted column
    let mut s = Scene::new(640, 480, 90.0);
    s.bands.push(Band {
        u_left: u_true,
        u_right: u_true + 40.0,
        v_top: 60.5,
        v_bottom: 420.5,
        delta: 70.0,
    });
    s.blur = 0.8;
    s.noise = 3.0;
    let undist = |u: f64, v: f64| {
        let p = cam.undistort_pixel(&Point2::new(u, v));
        (p.x, p.y)
    };
    let img = s.render_with(&undist);
    let edges = EdgeDetector::new(EdgeOptions::default())
        .unwrap()
        .detect(&img, Some(&cam))
        .unwrap();
    let e = edges
        .iter()
        .find(|e| (e.column - u_true).abs() < 1.0)
        .unwrap();
    let x_rc = Location::new(0.2, -0.05, 0.02);
    let ray = edge_ray_in_robot(e, &cam, &x_rc).unwrap();
    assert_abs_diff_eq!(
        ray.loc
            .distance(&x_rc.compose(&edge_ray(e, &cam).unwrap().loc)),
        0.0,
        epsilon = 1e-12
    );
    // The point in the robot frame, in metres.
    let p_r = x_rc.transform_point(&nalgebra::Vector2::new(zc / 1000.0, -xc / 1000.0));
    let x_wr = Location::new(1.0, 2.0, 0.7);
    let p_w = x_wr.transform_point(&p_r);
    let pair = Pairing::observed(
        &x_wr,
        EntityKind::Edge,
        &ray.loc,
        EntityKind::Point,
        &Location::new(p_w.x, p_w.y, 0.0),
    )
    .unwrap();
    let var = (&pair.g_e * &ray.cov * pair.g_e.transpose())[(0, 0)];
    assert!(pair.in_front());
    assert!(
        pair.f[0].abs() < 3.0 * var.sqrt(),
        "f {} σ {}",
        pair.f[0],
        var.sqrt()
    );
}

/// σθ honest: bearings of rendered edges at random columns across the image (with lens
/// distortion), NEES of θ in the 95 % band of χ²(n)/n.
#[test]
fn bearing_sigma_is_consistent_nees() {
    let cam = camera(2e-4);
    let f = cam.focal_length_pixels().x;
    let undist = |u: f64, v: f64| {
        let p = cam.undistort_pixel(&Point2::new(u, v));
        (p.x, p.y)
    };
    let mut det = EdgeDetector::new(EdgeOptions::default()).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut nees = 0.0;
    let mut n = 0;
    for trial in 0..20 {
        let mut s = Scene::new(640, 200, 110.0);
        s.blur = 0.8;
        s.noise = rng.random_range(2.0..5.0);
        s.noise_seed = trial;
        let mut truths = Vec::new();
        let mut u = 20.0 + rng.random_range(0.0..10.0);
        while u < 600.0 {
            let d: f64 = rng.random_range(25.0..60.0);
            s.bands.push(Band {
                u_left: u,
                u_right: u + 12.0,
                v_top: 20.5,
                v_bottom: 180.5,
                delta: if rng.random_bool(0.5) { d } else { -d },
            });
            truths.push(u);
            truths.push(u + 12.0);
            u += 12.0 + rng.random_range(15.0..40.0);
        }
        let img = s.render_with(&undist);
        let edges = det.detect(&img, Some(&cam)).unwrap();
        for t in truths {
            let Some(e) = edges.iter().find(|e| (e.column - t).abs() < 1.0) else {
                continue;
            };
            let ray = edge_ray(e, &cam).unwrap();
            let (theta_true, _) = bearing_from_column(t, 0.0, cam.sensor.cx, f);
            let err = ray.loc.phi - theta_true;
            nees += err * err / ray.cov[(1, 1)];
            n += 1;
        }
    }
    let mean = nees / f64::from(n);
    // 95 % band of χ²(n)/n, normal approximation (n > 300): 1 ± 1.96 √(2/n).
    let half = 1.96 * (2.0 / f64::from(n)).sqrt();
    println!("bearing NEES {mean:.3} over {n} edges (band ±{half:.3})");
    assert!(n > 300, "{n}");
    assert!((1.0 - half..=1.0 + half).contains(&mean), "NEES {mean}");
}

#[test]
fn vanishing_point_of_a_tilted_camera() {
    // Camera pitched and rolled; world z up. Two points of a vertical world line project on
    // an image line through the vertical vanishing point.
    let sensor = SensorConstants {
        cx: 319.5,
        cy: 239.5,
        ..SensorConstants::default()
    };
    let cam = Camera::from_rpy(
        sensor,
        8.0,
        0.0,
        [1.75, 0.1, 0.2],
        Vector3::new(100.0, 200.0, 3000.0),
    )
    .unwrap();
    let vp = cps_vision::edges::vertical_vanishing_point(&cam, &Vector3::z()).unwrap();
    for (x, y) in [(0.0, 0.0), (500.0, -300.0), (-400.0, 800.0)] {
        let a = cam.project_undistorted(&Point3::new(x, y, 0.0));
        let b = cam.project_undistorted(&Point3::new(x, y, 1500.0));
        let (Ok(a), Ok(b)) = (a, b) else { continue };
        // Collinearity of a, b and vp (homogeneous determinant, normalised).
        let m = Matrix3::new(a.x, b.x, vp[0], a.y, b.y, vp[1], 1.0, 1.0, vp[2]);
        let scale = (b - a).norm() * Vector3::new(vp[0], vp[1], vp[2]).norm();
        assert!(
            m.determinant().abs() / scale < 1e-9,
            "{}",
            m.determinant() / scale
        );
    }
}
