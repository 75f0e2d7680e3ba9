//! Imports an MRCLAM robot and prints the measurement residuals against the Vicon truth
//! (checks the bearing sign convention and measures the sensor's σ).
//!
//! `cargo run -p cps-dataset --example mrclam_residuals -- <MRCLAM_Dataset6 dir> [robot] [duration]`
#![allow(clippy::unwrap_used, clippy::expect_used)]

use cps_dataset::{MrclamOptions, import_mrclam};
use cps_spmodel::normalize_angle;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let dir = std::path::PathBuf::from(args.get(1).map_or("data/mrclam", String::as_str));
    let robot = args.get(2).map_or(3, |s| s.parse().unwrap());
    let duration = args.get(3).map(|s| s.parse().unwrap());
    let t0 = std::time::Instant::now();
    let (ds, stats) = import_mrclam(
        &dir,
        &MrclamOptions {
            robot,
            duration,
            ..MrclamOptions::default()
        },
    )
    .unwrap();
    println!("import: {:?}, {stats:?}", t0.elapsed());
    println!("{}", ds.manifest.description);
    let (mut dr, mut db, mut dbm) = (Vec::new(), Vec::new(), Vec::new());
    for m in &ds.landmarks {
        let Some(x) = ds.trajectory[m.step].truth else {
            continue;
        };
        let p = ds.map.edge(m.landmark).unwrap().point();
        let q = x.inverse_transform_point(&p);
        dr.push(m.range - q.norm());
        db.push(normalize_angle(m.bearing - q.y.atan2(q.x)));
        dbm.push(normalize_angle(-m.bearing - q.y.atan2(q.x)));
    }
    let stat = |v: &mut Vec<f64>| {
        let n = v.len() as f64;
        let mean = v.iter().sum::<f64>() / n;
        let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt();
        v.sort_by(f64::total_cmp);
        let med = v[v.len() / 2];
        let mut ad: Vec<f64> = v.iter().map(|x| (x - med).abs()).collect();
        ad.sort_by(f64::total_cmp);
        let mad = 1.4826 * ad[ad.len() / 2];
        let out = v.iter().filter(|x| (*x - med).abs() > 5.0 * mad).count();
        format!(
            "n {} mean {mean:.4} sd {sd:.4} median {med:.4} robust σ {mad:.4}, >5σ {out}",
            v.len()
        )
    };
    println!("range residual (m):         {}", stat(&mut dr));
    println!("bearing residual (rad, ccw): {}", stat(&mut db));
    println!("bearing residual (rad, cw):  {}", stat(&mut dbm));
    let last = ds
        .trajectory
        .iter()
        .rev()
        .find(|s| s.truth.is_some())
        .unwrap();
    let e = last.odometry.relative(&last.truth.unwrap());
    println!(
        "odometry error at t = {:.1} s: {:.3} m, {:.3} rad",
        last.time,
        e.x.hypot(e.y),
        e.phi
    );
}
