//! The injected noise and the odometry drift follow the configured models.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use approx::assert_abs_diff_eq;
use cps_sim::{Scenario, SimOptions, simulate_with};

#[test]
fn map_noise_has_the_theodolite_sigma() {
    let sc = Scenario::cps_lab().unwrap();
    let sigma = sc.map.edge_sigma;
    let (mut n, mut s2) = (0usize, 0.0);
    for seed in 0..25 {
        let exp = simulate_with(&sc, seed, &SimOptions::laser_only()).unwrap();
        for e in &exp.map.edges {
            let d = e.measured - e.truth;
            s2 += d.norm_squared();
            n += 2;
        }
    }
    let sd = (s2 / n as f64).sqrt();
    println!("map: {n} coordinates, sd {sd:.6} m");
    // relative sd of a sample sd ≈ 1/√(2n) ≈ 1.8 %; allow 8 %
    assert!((sd / sigma - 1.0).abs() < 0.08, "sd {sd}");
}

#[test]
fn true_locations_scatter_about_the_nominal_ones() {
    let sc = Scenario::cps_lab().unwrap();
    let sig = sc.trajectory.placement_sigma;
    let mut s2 = [0.0; 3];
    let mut n = 0usize;
    for seed in 0..20 {
        let exp = simulate_with(&sc, seed, &SimOptions::laser_only()).unwrap();
        for s in exp.trajectory.steps.iter().skip(1) {
            let e = s.nominal.relative(&s.truth);
            s2[0] += e.x * e.x;
            s2[1] += e.y * e.y;
            s2[2] += e.phi * e.phi;
            n += 1;
        }
    }
    let expect = [sig[0], sig[1], sig[2].to_radians()];
    for k in 0..3 {
        let sd = (s2[k] / n as f64).sqrt();
        assert!(
            (sd / expect[k] - 1.0).abs() < 0.1,
            "component {k}: sd {sd} vs {}",
            expect[k]
        );
    }
}

#[test]
fn systematic_odometry_drift_follows_the_wheel_model() {
    // A straight run along the corridor, no placement or wheel noise: the odometry must be
    // one arc with Δs = L (1 + (e_R + e_L)/2), Δθ = L (e_R − e_L) / (b (1 + e_b)).
    let mut sc = Scenario::cps_lab().unwrap();
    sc.trajectory.start = [1.0, 5.1, 0.0];
    sc.trajectory.waypoints = vec![[13.0, 5.1]];
    sc.trajectory.placement_sigma = [0.0; 3];
    sc.odometry.wheel_noise = 0.0;
    let o = sc.odometry;
    let exp = simulate_with(&sc, 1, &SimOptions::laser_only()).unwrap();
    let last = exp.trajectory.steps.last().unwrap();
    assert_abs_diff_eq!(last.truth.x, 13.0, epsilon = 1e-9);
    let l = 12.0;
    let ds = l * (1.0 + 0.5 * (o.right_scale_error + o.left_scale_error));
    let dth = l * (o.right_scale_error - o.left_scale_error)
        / (o.wheel_base * (1.0 + o.wheel_base_error));
    let r = ds / dth;
    assert_abs_diff_eq!(last.odometry.phi, dth, epsilon = 1e-9);
    assert_abs_diff_eq!(last.odometry.x, 1.0 + r * dth.sin(), epsilon = 1e-9);
    assert_abs_diff_eq!(last.odometry.y, 5.1 + r * (1.0 - dth.cos()), epsilon = 1e-9);
    println!(
        "straight 12 m: odometric heading {:.2}°, lateral {:.3} m",
        dth.to_degrees(),
        last.odometry.y - 5.1
    );
}

#[test]
fn odometry_drifts_visibly_on_the_default_lab() {
    let sc = Scenario::cps_lab().unwrap();
    let mut worst = 0.0f64;
    for seed in 0..5 {
        let exp = simulate_with(&sc, seed, &SimOptions::laser_only()).unwrap();
        let last = exp.trajectory.steps.last().unwrap();
        let e = (last.odometry.translation() - last.truth.translation()).norm();
        println!(
            "seed {seed}: final odometry error {e:.2} m, {:.1}°",
            cps_spmodel::normalize_angle(last.odometry.phi - last.truth.phi).to_degrees()
        );
        assert!(
            e > 0.5,
            "odometry should be useless by the end (error {e} m)"
        );
        worst = worst.max(e);
    }
    assert!(worst < 20.0);
}

/// The odometry error model the simulator writes into the manifest
/// (`output::odometry_noise`, the dataset's rotate–arc–rotate `OdometryNoise`) against the
/// simulated increments: per step the NEES of `d_u = ⊖u_odo ⊕ u_true` with the model's
/// covariance, averaged over seeds. The systematic wheel errors are the same in every seed,
/// so a consistent model sits a little above 3 on straight steps (their −0.3° heading bias
/// adds to the random error) and below it on turns (the bias has opposite signs on left and
/// right turns, the model covers their RMS).
#[test]
fn the_manifest_odometry_model_covers_the_simulated_increments() {
    let sc = Scenario::cps_lab().unwrap();
    let world = cps_sim::world::World::build(&sc.world).unwrap();
    let noise = cps_sim::output::odometry_noise(&sc.odometry, sc.trajectory.step_length);
    let (mut straight, mut turns) = ((0.0, 0usize), (0.0, 0usize));
    for seed in 1..=60 {
        let tr = cps_sim::trajectory::build(&sc.trajectory, &sc.odometry, &world, seed).unwrap();
        for w in tr.steps.windows(2) {
            let u = w[0].odometry.relative(&w[1].odometry);
            let ut = w[0].truth.relative(&w[1].truth);
            let d = u.relative(&ut);
            let e = nalgebra::Vector3::new(d.x, d.y, d.phi);
            let q = noise.covariance(&u);
            let nees = e.dot(&(q.try_inverse().unwrap() * e));
            let acc = if u.phi.abs() > 0.5 {
                &mut turns
            } else {
                &mut straight
            };
            acc.0 += nees;
            acc.1 += 1;
        }
    }
    let (s, t) = (straight.0 / straight.1 as f64, turns.0 / turns.1 as f64);
    let all = (straight.0 + turns.0) / (straight.1 + turns.1) as f64;
    println!(
        "odometry NEES: straight {s:.2} ({} steps), turns {t:.2} ({}), all {all:.2}",
        straight.1, turns.1
    );
    assert!((2.8..4.2).contains(&s), "straight steps: {s}");
    assert!((1.8..3.4).contains(&t), "turns: {t}");
    assert!((2.8..3.9).contains(&all), "all steps: {all}");
}
