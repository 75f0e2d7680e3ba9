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
    // A loose check only (a 50-run band for a mean of 50 × 50 values): the precise one
    // is `mean_nees_is_the_measured_value`.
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

/// Runs whose time-averaged robot NEES are pooled by [`mean_nees_is_the_measured_value`].
const RUNS_MEAN: usize = 200;

/// The mean over steps pools runs × steps values that are correlated in time within a run,
/// so a χ² band sized for that many samples would be far too narrow, and the band of the
/// test above (sized for 50 runs) is too wide to notice a covariance 1.2× off. The per-run
/// time averages are independent: over 200 runs their mean has a standard error of ≈ 0.1.
/// Measured (seeds 0–199, 2026-12-20): 2.985 with a standard error of 0.087 (the first 50
/// runs alone give 3.33); the bounds [2.7, 3.3] (3 ± 3.5 standard errors) hold it and
/// reject the same runs with a covariance scaled by 1.2 (2.49) or by 1/1.2 (3.58).
#[test]
fn mean_nees_is_the_measured_value() {
    let cfg = SimConfig::default();
    let steps = cfg.steps as f64;
    let run_means: Vec<f64> = (0..RUNS_MEAN as u64)
        .map(|s| run(&cfg, s).robot_nees.iter().sum::<f64>() / steps)
        .collect();
    let m = run_means.iter().sum::<f64>() / RUNS_MEAN as f64;
    let var = run_means.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (RUNS_MEAN - 1) as f64;
    let se = (var / RUNS_MEAN as f64).sqrt();
    eprintln!("robot NEES over {RUNS_MEAN} runs: mean {m:.3}, standard error {se:.3}");
    let bounds = 2.7..=3.3;
    assert!(
        bounds.contains(&m),
        "mean NEES {m} (standard error {se:.3})"
    );
    // The test can fail: a covariance 1.2× too large (NEES / 1.2) or too small (× 1.2).
    assert!(!bounds.contains(&(m / 1.2)) && !bounds.contains(&(m * 1.2)));
    assert!(se < 0.12, "standard error {se}");
}
