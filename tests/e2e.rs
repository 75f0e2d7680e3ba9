//! The paper's two experiments end to end on the default CPS-like dataset, with the accuracy
//! goals of the project asserted (README "Results"), and the `run-all` program's outputs.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use cps::eval::{TrajectoryEvaluation, evaluate};
use cps::experiments::laser_ekf::{self, LaserEkfOptions, map_errors};
use cps::experiments::monocular_eif::{self, MonocularEifOptions};
use cps_dataset::Dataset;

/// The default dataset (built-in lab scenario, seed 1), generated once per test binary.
pub(crate) fn dataset() -> &'static (PathBuf, Dataset) {
    static DS: OnceLock<(PathBuf, Dataset)> = OnceLock::new();
    DS.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("cps-e2e-{}", std::process::id()));
        let scenario = cps_sim::Scenario::cps_lab().expect("built-in scenario");
        let exp = cps_sim::simulate(&scenario, 1).expect("simulation");
        cps_sim::write_dataset(&exp, &dir).expect("dataset written");
        let ds = Dataset::load(&dir).expect("dataset reads back");
        (dir, ds)
    })
}

/// Bounds of one run, about twice the values measured on the default dataset (seed 1,
/// 2026-12-20; README "Results"): a regression that doubles an error fails.
struct Bounds {
    /// RMS position (m).
    rms_pos: f64,
    /// RMS heading (degrees).
    rms_hdg_deg: f64,
    /// Final position error (m).
    final_pos: f64,
    /// Lowest mean NEES accepted: half the measured value. The upper bound is the 95 %
    /// χ² band's (over-confidence fails); a single run's steps are correlated in time, so
    /// its lower band bound is informative only over many runs (tests/montecarlo.rs).
    min_nees: f64,
}

fn assert_goals(name: &str, e: &TrajectoryEvaluation, b: &Bounds) {
    let (rms_pos, rms_hdg_deg) = (b.rms_pos, b.rms_hdg_deg);
    println!(
        "{name}: RMS {:.4} m {:.3}°, final {:.4} m, inside 2σ {:?}, NEES {:.2}; odometry RMS {:.3} m",
        e.estimate.rms_position,
        e.estimate.rms_heading.to_degrees(),
        e.estimate.final_position,
        e.inside_2sigma,
        e.mean_nees,
        e.odometry.rms_position
    );
    assert!(
        e.estimate.rms_position <= rms_pos,
        "{name}: RMS position {}",
        e.estimate.rms_position
    );
    assert!(
        e.estimate.rms_heading.to_degrees() <= rms_hdg_deg,
        "{name}: RMS heading {}°",
        e.estimate.rms_heading.to_degrees()
    );
    for (k, c) in ["x", "y", "φ"].iter().enumerate() {
        assert!(
            e.inside_2sigma[k] >= 0.90,
            "{name}: only {:.1} % of steps inside 2σ in {c}",
            100.0 * e.inside_2sigma[k]
        );
    }
    assert!(
        e.estimate.final_position <= b.final_pos,
        "{name}: final position error {}",
        e.estimate.final_position
    );
    let (_, hi) = cps::eval::chi2_mean_bounds(3, e.steps_evaluated, 0.95);
    assert!(
        e.mean_nees <= hi && e.mean_nees >= b.min_nees,
        "{name}: mean NEES {} outside [{}, {hi}]",
        e.mean_nees,
        b.min_nees
    );
    // Odometry alone is far worse: that is the point of the paper's Fig. 3.
    assert!(
        e.odometry.rms_position > 10.0 * e.estimate.rms_position,
        "{name}: odometry not far worse"
    );
    assert!(
        e.odometry.rms_position > 0.3,
        "odometry drift too small to show anything"
    );
}

/// Measured: RMS 0.0033 m / 0.054°, final 0.0039 m, mean NEES 2.39.
const MONOCULAR: Bounds = Bounds {
    rms_pos: 0.007,
    rms_hdg_deg: 0.11,
    final_pos: 0.008,
    min_nees: 1.2,
};

/// Measured: RMS 0.0042 m / 0.051°, final 0.0010 m, mean NEES 1.29 (walls fitted across
/// spurious returns since cps-segments/2; before: 0.0064 m / 0.083°, 0.0014 m, 1.83).
const LASER: Bounds = Bounds {
    rms_pos: 0.009,
    rms_hdg_deg: 0.11,
    final_pos: 0.002,
    min_nees: 0.6,
};

#[test]
fn monocular_eif_meets_the_accuracy_goals() {
    let (dir, ds) = dataset();
    let r = monocular_eif::run(ds, dir, &MonocularEifOptions::default()).unwrap();
    let e = evaluate(&r.estimates).unwrap();
    assert_goals("monocular EIF", &e, &MONOCULAR);
    let paired: usize = r.steps.iter().map(|s| s.paired).sum();
    let suspect: usize = r.steps.iter().map(|s| s.suspect).sum();
    assert!(paired >= 3 * ds.steps(), "few pairings: {paired}");
    assert!(
        (suspect as f64) < 0.05 * paired as f64,
        "{suspect} of {paired} pairings look wrong"
    );
}

/// An iterated update that cannot converge (one iteration, tolerance 0) does not stop the
/// run: every fusion falls back to one plain EIF update, is counted, and the plain EIF
/// still meets the goals.
#[test]
fn monocular_eif_goes_on_when_the_iterated_update_does_not_converge() {
    let (dir, ds) = dataset();
    let mut opts = MonocularEifOptions::default();
    opts.iterated.max_iterations = 1;
    opts.iterated.tolerance = 0.0;
    let r = monocular_eif::run(ds, dir, &opts).unwrap();
    let fused = r.steps.iter().filter(|s| s.paired > 0).count();
    let unconverged: usize = r.steps.iter().map(|s| s.unconverged).sum();
    assert!(
        fused > 0 && unconverged >= fused,
        "{unconverged} of {fused}"
    );
    let e = evaluate(&r.estimates).unwrap();
    // Measured: RMS 0.0033 m / 0.054°, mean NEES 2.41: the same bounds.
    assert_goals("monocular EIF, plain updates", &e, &MONOCULAR);
    // With the default options no fusion falls back.
    let d = monocular_eif::run(ds, dir, &MonocularEifOptions::default()).unwrap();
    assert_eq!(d.steps.iter().map(|s| s.unconverged).sum::<usize>(), 0);
}

#[test]
fn laser_ekf_meets_the_accuracy_goals() {
    let (_, ds) = dataset();
    let r = laser_ekf::run(ds, &LaserEkfOptions::default()).unwrap();
    let e = evaluate(&r.estimates).unwrap();
    assert_goals("laser EKF", &e, &LASER);
    let errs = map_errors(&r.map, &ds.map.walls);
    // Measured: 39 segments (48 before walls were fitted across spurious returns).
    assert!(errs.len() >= 32, "map too small: {}", errs.len());
    let rms =
        (errs.iter().map(|m| m.distance * m.distance).sum::<f64>() / errs.len() as f64).sqrt();
    eprintln!(
        "laser map: {} segments, RMS of the largest endpoint distances {rms:.4} m",
        errs.len()
    );
    // Measured 4.9 mm.
    assert!(rms <= 0.010, "map endpoint RMS {rms} m");
    for m in &errs {
        assert!(m.wall.is_some(), "map segment {} matches no wall", m.index);
        assert!(
            m.distance <= 0.03 && m.angle <= 1f64.to_radians(),
            "map segment {m:?} off its wall"
        );
    }
}

fn run_all(dataset: &Path, out: &Path, threads: &str) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_cps"))
        .args(["run-all", "--dataset"])
        .arg(dataset)
        .arg("--out")
        .arg(out)
        .env("RAYON_NUM_THREADS", threads)
        .output()
        .expect("cps runs")
}

#[test]
fn run_all_writes_the_report_deterministically() {
    let (dir, _) = dataset();
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    let out = run_all(dir, &a, "1");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("monocular EIF") && stdout.contains("laser EKF"),
        "{stdout}"
    );
    for f in [
        "report.json",
        "report.md",
        "trajectory_true.tum",
        "trajectory_odometry.tum",
        "trajectory_monocular_eif.tum",
        "trajectory_laser_ekf.tum",
        "fig3_map_trajectories.svg",
        "fig3_map_trajectories.png",
        "fig6_edges_fusion.png",
        "fig7_eif_trajectory.png",
        "fig8_laser_map.png",
        "fig9_errors_monocular.png",
        "fig9_errors_laser.svg",
    ] {
        assert!(a.join(f).is_file(), "missing {f}");
    }
    // Nothing half-written is left behind.
    for e in std::fs::read_dir(&a).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().into_owned();
        assert!(!name.starts_with('.'), "temporary file {name} left");
    }
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(a.join("report.json")).unwrap()).unwrap();
    assert!(
        report["monocular"]["evaluation"]["estimate"]["rms_position"]
            .as_f64()
            .unwrap()
            < 0.05
    );
    // TUM lines: time x y z qx qy qz qw.
    let tum = std::fs::read_to_string(a.join("trajectory_laser_ekf.tum")).unwrap();
    assert!(tum.lines().skip(1).all(|l| l.split(' ').count() == 8));
    // Same inputs, other thread count: byte-identical report.json.
    let out = run_all(dir, &b, "2");
    assert!(out.status.success());
    assert_eq!(
        std::fs::read(a.join("report.json")).unwrap(),
        std::fs::read(b.join("report.json")).unwrap(),
        "report.json differs between 1 and 2 threads"
    );
}
