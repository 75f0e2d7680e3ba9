//! Monte Carlo consistency of the SPmap (Bar-Shalom et al. 2001, §5.4): over 50 seeded
//! runs of 50 steps with 10 points and 10 edges, the average NEES of the robot location lies
//! inside its 95 % χ² band.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{SimConfig, run};
use statrs::distribution::{ChiSquared, ContinuousCDF};

const RUNS: usize = 50;

/// The two-sided 95 % band of the average of `runs` NEES values of dimension `dim`.
fn band(dim: usize, runs: usize) -> (f64, f64) {
    let chi = ChiSquared::new((dim * runs) as f64).unwrap();
    (
        chi.inverse_cdf(0.025) / runs as f64,
        chi.inverse_cdf(0.975) / runs as f64,
    )
}

#[test]
fn robot_and_feature_nees_inside_chi2_bounds() {
    let cfg = SimConfig::default();
    let runs: Vec<_> = (0..RUNS as u64).map(|s| run(&cfg, s)).collect();
    let steps = cfg.steps;
    let (lo, hi) = band(3, RUNS);
    assert!(
        (lo - 2.36).abs() < 0.01 && (hi - 3.72).abs() < 0.01,
        "band {lo} {hi}"
    );
    let mean_at = |k: usize| runs.iter().map(|r| r.robot_nees[k]).sum::<f64>() / RUNS as f64;
    let per_step: Vec<f64> = (0..steps).map(mean_at).collect();
    let inside = per_step.iter().filter(|e| (lo..=hi).contains(*e)).count();
    let overall = per_step.iter().sum::<f64>() / steps as f64;
    eprintln!(
        "robot NEES: final {:.3}, mean over steps {:.3}, min {:.3}, max {:.3}, {inside}/{steps} steps inside [{lo:.2}, {hi:.2}]",
        per_step[steps - 1],
        overall,
        per_step.iter().cloned().fold(f64::INFINITY, f64::min),
        per_step.iter().cloned().fold(0.0, f64::max),
    );
    assert!(
        (lo..=hi).contains(&per_step[steps - 1]),
        "final NEES {}",
        per_step[steps - 1]
    );
    assert!((lo..=hi).contains(&overall), "mean NEES {overall}");
    assert!(
        inside * 10 >= steps * 8,
        "only {inside}/{steps} steps inside the band"
    );

    // Features: the NEES of every mapped feature at the end, averaged over features and
    // runs. The features of one run share the robot's error, so this is a sanity band (the
    // χ²(2·50) band of one feature), not an exact χ² test.
    let (lo2, hi2) = band(2, RUNS);
    for (name, kind) in [
        ("point", cps_spmodel::EntityKind::Point),
        ("edge", cps_spmodel::EntityKind::Edge),
    ] {
        let range = if kind == cps_spmodel::EntityKind::Point {
            0..cfg.n_points
        } else {
            cfg.n_points..cfg.n_points + cfg.n_edges
        };
        let vals: Vec<f64> = runs
            .iter()
            .flat_map(|r| r.feature_nees[range.clone()].iter().flatten().copied())
            .collect();
        assert!(
            vals.len() >= RUNS * range.len() * 9 / 10,
            "{name}s mapped: {}",
            vals.len()
        );
        let m = vals.iter().sum::<f64>() / vals.len() as f64;
        eprintln!(
            "{name} NEES: {m:.3} over {} features, band [{lo2:.2}, {hi2:.2}]",
            vals.len()
        );
        assert!((lo2..=hi2).contains(&m), "{name} NEES {m}");
    }
}
