//! The Monte Carlo consistency study on a few runs: the NEES and NIS statistics exist, are
//! pooled as documented and lie near the measured values (the full study is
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
    // Measured 0.69 (laser, 4 runs) and 0.74 (monocular, 1 run), 2026-12-20.
    assert!(
        c.anis > 0.5 && c.anis < 1.05,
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
    eprintln!(
        "laser ANEES {} ANIS {}",
        r.laser_ekf.anees, r.laser_ekf.anis
    );
    // Measured 1.36 over these 4 runs (the 300-run study gives 2.98: a few runs of
    // time-correlated errors sit far from 3, docs/montecarlo.md).
    assert!(
        r.laser_ekf.anees > 0.9 && r.laser_ekf.anees < 2.0,
        "laser ANEES {}",
        r.laser_ekf.anees
    );
    assert_eq!(r.laser_ekf.runs_diverged, 0);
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
    eprintln!("monocular ANEES {} ANIS {}", m.anees, m.anis);
    // Measured 3.61 on this run.
    assert!(
        m.anees > 2.4 && m.anees < 5.0,
        "monocular ANEES {}",
        m.anees
    );
    let dir = std::env::temp_dir().join(format!("cps-mc-test-{}", std::process::id()));
    montecarlo::write(&dir, &r).unwrap();
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("montecarlo.json")).unwrap()).unwrap();
    assert!(json["monocular_eif"]["anis"].is_number());
    assert!(json["monocular_eif"]["steps"][5]["nis_bounds"].is_array());
    let _ = std::fs::remove_dir_all(&dir);
}

/// The 100-run study of docs/montecarlo.md and the README (seeds 1–100, both experiments),
/// asserted against its documented run-spread intervals: monocular ANEES 2.980 in
/// [2.86, 3.10], laser 2.775 in [2.42, 3.13], no run diverged or failed. Minutes in
/// release: `scripts/ignored-tests.sh` runs it with the other whole-data tests.
#[test]
#[ignore = "the 100-run study, minutes in release"]
fn study_of_100_runs_matches_the_docs() {
    let sc = cps_sim::Scenario::cps_lab().unwrap();
    let r = montecarlo::run(&sc, 100, 1, false).unwrap();
    let m = r.monocular_eif.as_ref().unwrap();
    let l = &r.laser_ekf;
    eprintln!(
        "monocular ANEES {} ANIS {}; laser ANEES {} ANIS {}",
        m.anees, m.anis, l.anees, l.anis
    );
    assert_eq!((m.runs, l.runs), (100, 100));
    assert!(
        (2.86..=3.10).contains(&m.anees),
        "monocular ANEES {}",
        m.anees
    );
    assert!((2.42..=3.13).contains(&l.anees), "laser ANEES {}", l.anees);
    assert_eq!(m.runs_diverged + l.runs_diverged, 0);
    // Documented ANIS per dof: 0.72 (monocular), 0.73 (laser).
    assert!((0.6..=0.85).contains(&m.anis), "monocular ANIS {}", m.anis);
    assert!((0.6..=0.85).contains(&l.anis), "laser ANIS {}", l.anis);
}
