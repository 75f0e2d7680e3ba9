//! The rig (camera locations in the robot frame) and the laser–camera calibration on
//! synthetic data: estimates against the truth, and Monte Carlo NEES inside χ² bounds.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use cps_spmodel::{Location, UncertainLocation};
use cps_vision::VisionError;
use cps_vision::camera::{Camera, SensorConstants};
use cps_vision::rig::{
    EdgeSighting, PatternPlacement, RigCamera, TrinocularRig, calibrate_laser_camera,
    camera_in_robot,
};
use cps_vision::target::{SquareGridTarget, TargetDetection};
use nalgebra::{Matrix2, Matrix3, Point2, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// 95 % band of the mean NEES of dimension 3 over 100 runs (DESIGN.md).
const NEES3_100: (f64, f64) = (2.54, 3.50);

fn nees(est: &UncertainLocation, truth: &Location) -> f64 {
    let p = est.loc.relative(truth).to_vector();
    let c = Matrix3::from_fn(|i, j| est.cov[(i, j)]);
    (p.transpose() * c.try_inverse().unwrap() * p)[(0, 0)]
}

fn sensor() -> SensorConstants {
    SensorConstants::new(640.0, 640.0, 0.01, 0.01, 320.0, 240.0, 1.0).unwrap()
}

/// A camera at planar location `x_rc` (optical axis horizontal) and height `h`, seen
/// relative to a pattern at `placement`: its (R, T) with `p_c = R p_w + T`.
fn camera_for(x_rc: &Location, h: f64, placement: &PatternPlacement) -> Camera {
    let (s, c) = x_rc.phi.sin_cos();
    // Rows: camera x (right), y (down), z (forward) in the robot frame.
    let r_cr = Matrix3::new(s, -c, 0.0, 0.0, 0.0, -1.0, c, s, 0.0);
    let (r_rp, t_rp) = placement.pose_in_robot();
    let c_r = Vector3::new(x_rc.x, x_rc.y, h);
    Camera::new(sensor(), 8.0, 1e-3, r_cr * r_rp, r_cr * (t_rp - c_r)).unwrap()
}

fn noisy_detection(
    cam: &Camera,
    target: &SquareGridTarget,
    sigma: f64,
    rng: &mut ChaCha8Rng,
) -> TargetDetection {
    let n = Normal::new(0.0, sigma).unwrap();
    let world = target.world_points();
    let image: Vec<Point2<f64>> = world
        .iter()
        .map(|w| {
            let p = cam.project(w).unwrap();
            assert!(
                p.x > 0.0 && p.x < 639.0 && p.y > 0.0 && p.y < 479.0,
                "{p:?}"
            );
            Point2::new(p.x + n.sample(rng), p.y + n.sample(rng))
        })
        .collect();
    TargetDetection {
        image_points: image,
        world_points: world,
        cols: target.cols,
        rows: target.rows,
    }
}

/// Three cameras, each calibrated against a pattern placed in front of it; the placement
/// is measured with noise (σ 2 mm, 2 mm, 5 mrad) and the corners carry σ = 0.2 px.
#[test]
fn rig_locations_and_relative_locations_are_consistent() {
    let target = SquareGridTarget::cps_default();
    let truth = [
        Location::new(150.0, 120.0, 0.35),
        Location::new(160.0, 0.0, 0.0),
        Location::new(150.0, -120.0, -0.35),
    ];
    let place_cov = Matrix3::from_diagonal(&Vector3::new(4.0, 4.0, 25e-6));
    let pn = [
        Normal::new(0.0, 2.0).unwrap(),
        Normal::new(0.0, 2.0).unwrap(),
        Normal::new(0.0, 5e-3).unwrap(),
    ];
    let mut rng = ChaCha8Rng::seed_from_u64(41);
    let runs = 100;
    let mut nees_cam = 0.0;
    let mut nees_rel = 0.0;
    let mut max_err: f64 = 0.0;
    for _ in 0..runs {
        let mut cams = Vec::new();
        for (k, x_rc) in truth.iter().enumerate() {
            // The pattern 800 mm ahead of the camera, facing it, corner 0 up-left of the axis.
            let ahead = x_rc.compose(&Location::new(800.0, 160.0, 0.0));
            let placement_true = PatternPlacement {
                x_rp: Location::new(ahead.x, ahead.y, x_rc.phi),
                z: 700.0,
                cov: place_cov,
            };
            let cam = camera_for(x_rc, 600.0, &placement_true);
            let det = noisy_detection(&cam, &target, 0.2, &mut rng);
            let measured = PatternPlacement {
                x_rp: Location::new(
                    placement_true.x_rp.x + pn[0].sample(&mut rng),
                    placement_true.x_rp.y + pn[1].sample(&mut rng),
                    placement_true.x_rp.phi + pn[2].sample(&mut rng),
                ),
                ..placement_true
            };
            let (_, ul) = camera_in_robot(&cam, &det, &measured, Some(0.2)).unwrap();
            max_err = max_err.max((ul.loc.translation() - x_rc.translation()).norm());
            nees_cam += nees(&ul, x_rc);
            cams.push(RigCamera {
                name: ["left", "center", "right"][k].into(),
                camera: cam,
                x_rc: ul,
            });
        }
        let rig = TrinocularRig::new(cams).unwrap();
        let rel = rig.relative(0, 2).unwrap();
        nees_rel += nees(&rel, &truth[0].relative(&truth[2]));
    }
    let (a, b) = (nees_cam / (3 * runs) as f64, nees_rel / runs as f64);
    eprintln!("rig: max position error {max_err:.2} mm, mean NEES camera {a:.2}, relative {b:.2}");
    assert!(max_err < 25.0, "{max_err}");
    // 300 camera samples: band of χ²(900)/300.
    assert!((2.66..3.34).contains(&a), "{a}");
    assert!((NEES3_100.0..NEES3_100.1).contains(&b), "{b}");
}

#[test]
fn rig_needs_three_cameras() {
    let e = TrinocularRig::new(Vec::new()).unwrap_err();
    assert!(matches!(e, VisionError::TooFewObservations { .. }));
}

fn sightings(x_cl: &Location, n: usize, rng: &mut ChaCha8Rng, noisy: bool) -> Vec<EdgeSighting> {
    let sb = 1e-3;
    let sl = 10.0;
    let nb = Normal::new(0.0, sb).unwrap();
    let nl = Normal::new(0.0, sl).unwrap();
    (0..n)
        .map(|_| {
            let range = rng.random_range(1000.0..4000.0);
            let bearing: f64 = rng.random_range(-0.5..0.5);
            let p_c = Vector2::new(range * bearing.cos(), range * bearing.sin());
            let p_l = x_cl.inverse_transform_point(&p_c);
            let (db, dl) = if noisy {
                (nb.sample(rng), Vector2::new(nl.sample(rng), nl.sample(rng)))
            } else {
                (0.0, Vector2::zeros())
            };
            EdgeSighting {
                bearing: bearing + db,
                sigma_bearing: sb,
                point_l: p_l + dl,
                cov_l: Matrix2::identity() * sl * sl,
            }
        })
        .collect()
}

#[test]
fn laser_camera_calibration_is_consistent() {
    let x_cl = Location::new(-150.0, 20.0, 0.08);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    // Exact data: exact answer.
    let cal = calibrate_laser_camera(&sightings(&x_cl, 5, &mut rng, false)).unwrap();
    assert!(cal.x_cl.loc.distance(&x_cl) < 1e-6);
    assert!((cal.x_cl.loc.phi - x_cl.phi).abs() < 1e-9);
    let runs = 100;
    let mut total = 0.0;
    let mut chi2 = 0.0;
    for _ in 0..runs {
        let s = sightings(&x_cl, 10, &mut rng, true);
        let cal = calibrate_laser_camera(&s).unwrap();
        total += nees(&cal.x_cl, &x_cl);
        chi2 += cal.chi2;
    }
    let m = total / runs as f64;
    let sd = |k: usize| cal_sd(&x_cl, k);
    eprintln!(
        "laser-camera: mean NEES {m:.2}, mean χ² {:.2} (dof 7); σ ≈ {:.1} mm, {:.1} mm, {:.4} rad",
        chi2 / runs as f64,
        sd(0),
        sd(1),
        sd(2)
    );
    assert!((NEES3_100.0..NEES3_100.1).contains(&m), "{m}");
    assert!((5.5..8.5).contains(&(chi2 / runs as f64)));
}

fn cal_sd(x_cl: &Location, k: usize) -> f64 {
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let cal = calibrate_laser_camera(&sightings(x_cl, 10, &mut rng, true)).unwrap();
    cal.x_cl.cov[(k, k)].sqrt()
}

#[test]
fn laser_camera_bad_input() {
    let x_cl = Location::new(-150.0, 20.0, 0.08);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let s = sightings(&x_cl, 6, &mut rng, false);
    assert!(matches!(
        calibrate_laser_camera(&s[..2]),
        Err(VisionError::TooFewObservations { .. })
    ));
    let mut bad = s.clone();
    bad[3].bearing = f64::NAN;
    assert!(matches!(
        calibrate_laser_camera(&bad),
        Err(VisionError::NonFiniteInput { index: 3, .. })
    ));
    // Every sighting the same edge: x_CL is undetermined.
    let same = vec![s[0]; 5];
    let e = calibrate_laser_camera(&same).unwrap_err();
    assert!(matches!(e, VisionError::Degenerate { .. }), "{e:?}");
}

mod properties {
    use super::*;
    use cps_spmodel::numerical_jacobian;
    use cps_vision::rig::{camera_location_in_pattern, laser_camera_constraint};
    use nalgebra::DVector;
    use proptest::prelude::*;

    proptest! {
        /// The analytic gradient of the laser–camera constraint equals a numerical one.
        #[test]
        fn constraint_gradient_matches_numerical(
            x in -500.0..500.0f64, y in -500.0..500.0f64, phi in -3.0..3.0f64,
            bearing in -0.8..0.8f64, px in 500.0..4000.0f64, py in -2000.0..2000.0f64,
        ) {
            let s = EdgeSighting {
                bearing,
                sigma_bearing: 1e-3,
                point_l: Vector2::new(px, py),
                cov_l: Matrix2::identity() * 25.0,
            };
            let x0 = Vector3::new(x, y, phi);
            let (_, _, j) = laser_camera_constraint(&s, &x0);
            let num = numerical_jacobian(
                |v: &DVector<f64>| DVector::from_element(1, laser_camera_constraint(&s, &Vector3::new(v[0], v[1], v[2])).0),
                &DVector::from_vec(vec![x, y, phi]),
                1e-6,
            );
            for k in 0..3 {
                prop_assert!((j[k] - num[(0, k)]).abs() < 1e-5 * (1.0 + j[k].abs()), "{k}: {} vs {}", j[k], num[(0, k)]);
            }
        }

        /// A placement seen from itself is the identity; mapping a → b → a is the identity.
        #[test]
        fn placement_frames_compose(
            ax in -2000.0..2000.0f64, ay in -2000.0..2000.0f64, aphi in -3.1..3.1f64, az in 0.0..1500.0f64,
            bx in -2000.0..2000.0f64, by in -2000.0..2000.0f64, bphi in -3.1..3.1f64, bz in 0.0..1500.0f64,
        ) {
            let a = PatternPlacement { x_rp: Location::new(ax, ay, aphi), z: az, cov: Matrix3::zeros() };
            let b = PatternPlacement { x_rp: Location::new(bx, by, bphi), z: bz, cov: Matrix3::zeros() };
            let (r, t) = a.to_frame_of(&a);
            prop_assert!((r - Matrix3::identity()).norm() < 1e-12 && t.norm() < 1e-9);
            let (rab, tab) = a.to_frame_of(&b);
            let (rba, tba) = b.to_frame_of(&a);
            prop_assert!((rba * rab - Matrix3::identity()).norm() < 1e-12);
            prop_assert!((rba * tab + tba).norm() < 1e-8);
        }

        /// The planar camera location from (R, T) agrees with the 3D geometry: x_RP ⊕ x_PC
        /// is the camera centre's floor projection and its axis heading in the robot frame.
        #[test]
        fn camera_location_matches_3d(
            cx in 0.0..500.0f64, cy in -300.0..300.0f64, cphi in -1.0..1.0f64,
            d in 500.0..1500.0f64, turn in -0.4..0.4f64, tilt in -0.2..0.2f64,
        ) {
            let x_rc = Location::new(cx, cy, cphi);
            let ahead = x_rc.compose(&Location::new(d, 100.0, 0.0));
            let p = PatternPlacement { x_rp: Location::new(ahead.x, ahead.y, cphi + turn), z: 700.0, cov: Matrix3::zeros() };
            // Camera rows in the robot frame, pitched by `tilt` about its x axis.
            let (s, c) = cphi.sin_cos();
            let (st, ct) = tilt.sin_cos();
            let xr = Vector3::new(s, -c, 0.0);
            let zr0 = Vector3::new(c, s, 0.0);
            let yr0 = Vector3::new(0.0, 0.0, -1.0);
            let zr = zr0 * ct + yr0 * st;
            let yr = zr.cross(&xr);
            let r_cr = Matrix3::from_rows(&[xr.transpose(), yr.transpose(), zr.transpose()]);
            let (r_rp, t_rp) = p.pose_in_robot();
            let c_r = Vector3::new(cx, cy, 600.0);
            let (r, t) = (r_cr * r_rp, r_cr * (t_rp - c_r));
            let got = p.x_rp.compose(&camera_location_in_pattern(&r, &t));
            prop_assert!((got.x - cx).abs() < 1e-6 && (got.y - cy).abs() < 1e-6, "{got:?}");
            prop_assert!(cps_spmodel::normalize_angle(got.phi - cphi).abs() < 1e-9);
        }
    }
}
