//! Synthetic rooms: detection, accuracy, corners and the honesty of the (ρ, α) covariance.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::*;
use cps_laser::{SegmentationOptions, Segmenter};
use cps_spmodel::Location;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn run_rooms(seed: u64, n: usize, spec: RoomSpec) -> Eval {
    run_rooms_with(seed, n, spec, &sick_template())
}

fn run_rooms_with(seed: u64, n: usize, spec: RoomSpec, tpl: &cps_laser::Scan) -> Eval {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut seg = Segmenter::new(SegmentationOptions::default()).unwrap();
    let mut total = Eval::default();
    for _ in 0..n {
        let (w, h) = (rng.random_range(4.0..8.0), rng.random_range(3.0..6.0));
        let robot = v(
            rng.random_range(1.0..w - 1.0),
            rng.random_range(1.0..h - 1.0),
        );
        let room = make_room(&mut rng, spec, &robot, w, h);
        let x_wr = Location::new(robot.x, robot.y, rng.random_range(-3.1..3.1));
        let (scan, ids) = noisy_scan(&mut rng, &room.world, &x_wr, tpl, 3);
        let f = seg.segment(&scan).unwrap();
        total.add(&evaluate(&room, &x_wr, &ids, &f));
    }
    total
}

#[test]
fn cluttered_rooms_detection_and_accuracy() {
    let e = run_rooms(1, 300, RoomSpec::cluttered());
    let (sr, sa) = e.std();
    let ce_max = e.corner_errors.iter().cloned().fold(0.0, f64::max);
    let ce_in = e.corner_errors.iter().filter(|&&d| d <= 0.02).count();
    println!(
        "rooms: true walls {} detected {:.4} | segments {} false {:.4} | leaves {}/{} | \
         rho std {:.2} mm alpha std {:.3} deg | mean NEES {:.3} (pure {:.3}) | corners {} within 2 cm {} max {:.3} m",
        e.true_walls,
        e.detection_rate(),
        e.segments,
        e.false_rate(),
        e.leaves_detected,
        e.leaves_true,
        sr * 1e3,
        sa.to_degrees(),
        e.mean_nees(),
        e.mean_nees_pure(),
        e.corner_errors.len(),
        ce_in,
        ce_max
    );
    let de_in = e.door_errors.iter().filter(|&&d| d <= 0.05).count();
    println!(
        "door frames: {} features, {} within 5 cm of a true jamb or corner",
        e.door_errors.len(),
        de_in
    );
    assert!(de_in as f64 >= 0.8 * e.door_errors.len() as f64);
    let med = |v: &[f64]| {
        let mut v = v.to_vec();
        v.sort_by(|a, b| a.partial_cmp(b).unwrap());
        (
            v[v.len() / 2],
            v.iter().filter(|&&x| x <= 5.991).count() as f64 / v.len() as f64,
        )
    };
    println!(
        "corner NEES median/frac<5.99: {:?}; door frame: {:?}",
        med(&e.corner_nees),
        med(&e.door_nees)
    );
    // The point covariances are roughly honest: the median NEES (χ²₂ median 1.39) and the
    // share inside the 95 % gate, robust to the few features matched to the wrong edge.
    let (cm, cf) = med(&e.corner_nees);
    let (dm, df) = med(&e.door_nees);
    assert!((1.0..=2.0).contains(&cm) && cf >= 0.9, "corners {cm} {cf}");
    assert!(
        (1.0..=2.0).contains(&dm) && df >= 0.85,
        "door frames {dm} {df}"
    );
    // Segments whose points all lie on their surface: mean NEES inside the 95 % χ² band.
    {
        use statrs::distribution::{ChiSquared, ContinuousCDF};
        let n = e.nees_pure.len() as f64;
        let chi = ChiSquared::new(2.0 * n).unwrap();
        let (lo, hi) = (chi.inverse_cdf(0.025) / n, chi.inverse_cdf(0.975) / n);
        println!(
            "pure segments: {n} NEES {:.4} band [{lo:.4}, {hi:.4}]",
            e.mean_nees_pure()
        );
        assert!((lo..=hi).contains(&e.mean_nees_pure()));
    }
    assert!(
        e.detection_rate() >= 0.95,
        "detection {}",
        e.detection_rate()
    );
    assert!(e.false_rate() <= 0.03, "false {}", e.false_rate());
    assert!(sr <= 0.008, "rho std {sr}");
    assert!(sa <= 0.25f64.to_radians(), "alpha std {sa}");
    assert!(e.leaves_detected as f64 >= 0.9 * e.leaves_true as f64);
    assert!(e.corner_errors.len() >= 200);
    assert!(ce_in as f64 >= 0.98 * e.corner_errors.len() as f64);
}

/// The stated (ρ, α) covariance is honest: over 1200 seeded scans (181 beams at 1°, one
/// long wall at a random distance and bearing, so that the test stays fast and isolates the
/// fit), the mean NEES of the (ρ, α) errors lies inside the two-sided 95 % χ² band for 2 dof.
/// (In the cluttered rooms above, the mean NEES is reported too; see docs/laser.md.)
#[test]
fn nees_of_rho_alpha_is_consistent() {
    use statrs::distribution::{ChiSquared, ContinuousCDF};
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut seg = Segmenter::new(SegmentationOptions::default()).unwrap();
    let tpl = cps_laser::Scan::uniform(
        -std::f64::consts::FRAC_PI_2,
        1f64.to_radians(),
        vec![0.0; 181],
    )
    .with_range_limits(0.02, 30.0);
    let mut nees = Vec::new();
    let scans = 1200;
    for _ in 0..scans {
        let mut world = cps_laser::synthetic::World::default();
        let d = rng.random_range(1.0..5.0);
        world.add_wall(v(d, -30.0), v(d, 30.0));
        let x_wr = Location::new(0.0, 0.0, rng.random_range(-0.8..0.8));
        let (scan, _) = noisy_scan(&mut rng, &world, &x_wr, &tpl, 0);
        let f = seg.segment(&scan).unwrap();
        let (rho, alpha) = true_line(&world, 0, &x_wr);
        for s in &f.segments {
            let e = nalgebra::Vector2::new(
                s.line.rho - rho,
                cps_spmodel::normalize_angle(s.line.alpha - alpha),
            );
            nees.push((e.transpose() * s.line.cov.try_inverse().unwrap() * e)[(0, 0)]);
        }
    }
    let n = nees.len() as f64;
    let mean = nees.iter().sum::<f64>() / n;
    let chi = ChiSquared::new(2.0 * n).unwrap();
    let (lo, hi) = (chi.inverse_cdf(0.025) / n, chi.inverse_cdf(0.975) / n);
    println!(
        "NEES over {scans} scans, {} segments: mean {mean:.4}, 95% band [{lo:.4}, {hi:.4}]",
        nees.len()
    );
    assert!(nees.len() >= 1000);
    assert!(
        mean >= lo && mean <= hi,
        "mean NEES {mean} outside [{lo}, {hi}]"
    );
}

/// A sensor mounted off the robot's origin, with explicit beam angles (1°, 181 beams over
/// 180°) and range-dependent noise: outputs stay in the robot frame. With 1° beams more
/// segments swallow a few points of a jamb or a neighbouring face, so the thresholds are
/// looser than for the 0.5° scans above.
#[test]
fn offset_sensor_explicit_angles() {
    let angles: Vec<f64> = (0..181).map(|i| (-90.0 + i as f64).to_radians()).collect();
    let tpl = cps_laser::Scan {
        angles: cps_laser::BeamAngles::Explicit(angles),
        ranges: vec![0.0; 181],
        min_range: 0.02,
        max_range: 30.0,
        x_rs: Location::new(0.25, -0.05, 0.1),
        noise: cps_laser::NoiseModel {
            sigma_range: 0.008,
            sigma_range_per_m: 0.001,
            sigma_bearing: 0.0005,
        },
    };
    let e = run_rooms_with(3, 150, RoomSpec::cluttered(), &tpl);
    let (sr, sa) = e.std();
    println!(
        "offset sensor: detected {:.4} false {:.4} rho std {:.2} mm alpha std {:.3} deg mean NEES {:.3} (pure {:.3}, {} of {})",
        e.detection_rate(),
        e.false_rate(),
        sr * 1e3,
        sa.to_degrees(),
        e.mean_nees(),
        e.mean_nees_pure(),
        e.nees_pure.len(),
        e.nees.len()
    );
    // False ≤ 0.07 (0.046 before segment extents were widened over the end points within
    // the gate: at 1° a few jamb or corner-vertex points then make a short segment fall
    // below the 80 %-on-one-surface rule of this test).
    assert!(e.detection_rate() >= 0.9 && e.false_rate() <= 0.07);
    assert!(sr <= 0.01 && sa <= 0.4f64.to_radians());
    // Segments whose points all lie on one surface: the covariance is honest to ~10 %.
    assert!((1.8..2.4).contains(&e.mean_nees_pure()));
}
