//! The Monte Carlo consistency study on a few runs: the NEES and NIS statistics exist, are
//! pooled as documented and lie inside loose bounds (the full study is
//! `cps montecarlo --runs 100`, docs/montecarlo.md).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use cps::montecarlo::{self, ExperimentConsistency};

fn check_nis(c: &ExperimentConsistency, runs: usize) {
    assert_eq!(c.runs, runs);
    assert!(c.nis_dof > 0, "{}: no update", c.experiment);
    assert!(
        c.anis_bounds.0 < 1.0 && 1.0 < c.anis_bounds.1,
        "{}: ANIS band {:?}",
        c.experiment,
        c.anis_bounds
    );
    // Loose: over-confidence or a broken S would give tens or thousands.
    assert!(
        c.anis > 0.1 && c.anis < 3.0,
        "{}: ANIS per dof {}",
        c.experiment,
        c.anis
    );
    let mut pooled = 0;
    for s in &c.steps {
        assert!(s.nis_runs <= runs);
        pooled += s.nis_dof;
        if s.nis_dof > 0 {
            assert!(s.nis_per_dof.is_finite() && s.nis_per_dof >= 0.0);
            assert!(s.nis_bounds.0 < 1.0 && 1.0 < s.nis_bounds.1);
        } else {
            assert!(s.nis_per_dof.is_nan());
        }
    }
    assert_eq!(pooled, c.nis_dof);
    let shares = c.nis_steps_inside + c.nis_steps_above + c.nis_steps_below;
    assert!((shares - 1.0).abs() < 1e-9, "{shares}");
    assert_eq!(c.run_nis_per_dof.len(), runs);
}

#[test]
fn laser_only_study_reports_nis() {
    let sc = cps_sim::Scenario::cps_lab().unwrap();
    let r = montecarlo::run(&sc, 4, 1, true).unwrap();
    assert!(r.monocular_eif.is_none());
    check_nis(&r.laser_ekf, 4);
    assert!(r.laser_ekf.anees.is_finite());
    let md = montecarlo::markdown(&r);
    assert!(md.contains("ANIS per dof"), "{md}");
}

#[test]
fn monocular_run_is_consistent_and_reports_nis() {
    let sc = cps_sim::Scenario::cps_lab().unwrap();
    let r = montecarlo::run(&sc, 1, 2, false).unwrap();
    let m = r.monocular_eif.as_ref().unwrap();
    check_nis(m, 1);
    assert_eq!(m.runs_diverged, 0);
    assert!(m.anees < 6.0, "monocular ANEES {}", m.anees);
    let dir = std::env::temp_dir().join(format!("cps-mc-test-{}", std::process::id()));
    montecarlo::write(&dir, &r).unwrap();
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("montecarlo.json")).unwrap()).unwrap();
    assert!(json["monocular_eif"]["anis"].is_number());
    assert!(json["monocular_eif"]["steps"][5]["nis_bounds"].is_array());
    let _ = std::fs::remove_dir_all(&dir);
}
