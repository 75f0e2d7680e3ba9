//! JCBB against nearest neighbour and unique candidate on seeded SLAM scenes: how often
//! each pairs every observation correctly, and JCBB's time (median, 95th percentile, worst)
//! and node counts. Run with
//! `cargo run --release -p cps-association --example jcbb_study [scenes]`
//! (`SIGMA_PHI_DEG=1` changes the robot's heading σ; `ORDER=given|fewest` the level order;
//! `MAX_NODES=n` the node budget).
#![allow(clippy::unwrap_used, clippy::expect_used)]

#[path = "../benches/common/scene.rs"]
mod scene;

use std::time::Instant;

use cps_association::{
    ChiSquareGate, CompatibilityMatrix, JcbbOptions, ObservationOrder, UniqueCandidateOptions,
    jcbb, jcbb_relinearized, nearest_neighbour, unique_candidate,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Repetitions per scene; the minimum wall-clock time is kept, which filters out the
/// preemptions of the shared machine.
const REPS: usize = 5;

/// The minimum wall-clock time (ms) of `REPS` runs of `f`, and its last result.
fn min_time<T>(mut f: impl FnMut() -> T) -> (f64, T) {
    let mut best = f64::INFINITY;
    let mut out = None;
    for _ in 0..REPS {
        let t = Instant::now();
        let r = f();
        best = best.min(t.elapsed().as_secs_f64() * 1e3);
        out = Some(r);
    }
    (best, out.expect("REPS > 0"))
}

fn percentile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn main() {
    let runs: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(200);
    let gate = ChiSquareGate::default();
    let mut opts = JcbbOptions::default();
    match std::env::var("ORDER").as_deref() {
        Ok("given") => opts.order = ObservationOrder::Given,
        Ok("fewest") => opts.order = ObservationOrder::FewestCandidatesFirst,
        _ => {}
    }
    if let Some(n) = std::env::var("MAX_NODES").ok().and_then(|s| s.parse().ok()) {
        opts.max_nodes = Some(n);
    }
    println!(
        "| scene | strategy | all pairings right | pairings right | time median / p95 / max (ms, best of 5 runs) | nodes median / max | budget hit |"
    );
    println!("|---|---|---|---|---|---|---|");
    for (n_obs, n_feat, clutter, twins) in [
        (20, 50, 0, 0.0),
        (20, 50, 5, 0.0),
        (30, 200, 0, 0.0),
        (30, 200, 8, 0.0),
        (20, 50, 5, 0.5),
        (30, 200, 8, 0.5),
    ] {
        let mut rng = ChaCha8Rng::seed_from_u64(99 + n_obs as u64 + n_feat as u64 + clutter as u64);
        let mut spec = scene::SceneSpec::new(n_obs, n_feat);
        spec.num_clutter = clutter;
        spec.twin_fraction = twins;
        if let Some(deg) = std::env::var("SIGMA_PHI_DEG")
            .ok()
            .and_then(|s| s.parse::<f64>().ok())
        {
            spec.sigma_phi = deg.to_radians();
        }
        let name = format!(
            "{n_obs}×{n_feat}{}{}",
            if clutter > 0 {
                format!(" +{clutter} clutter")
            } else {
                String::new()
            },
            if twins > 0.0 { " twins 50 %" } else { "" }
        );
        let (mut ok, mut right, mut times, mut nodes, mut hit) =
            ([0usize; 5], [0usize; 5], Vec::new(), Vec::new(), 0);
        let (mut times2, mut hit2) = (Vec::new(), 0);
        let total = runs * (n_obs + clutter);
        for _ in 0..runs {
            let s = scene::generate(&spec, &mut rng);
            let (t, (compat, jc)) = min_time(|| {
                let compat = CompatibilityMatrix::compute(&s.model, &s.p, &gate).unwrap();
                let jc = jcbb(&compat, &s.p, &gate, &opts).unwrap();
                (compat, jc)
            });
            times.push(t);
            nodes.push(jc.nodes as f64);
            hit += usize::from(!jc.is_complete());
            let nn = nearest_neighbour(&compat, &s.p, &gate).unwrap();
            let uc =
                unique_candidate(&compat, &s.p, &gate, UniqueCandidateOptions::default()).unwrap();
            let ucc = unique_candidate(
                &compat,
                &s.p,
                &gate,
                UniqueCandidateOptions {
                    conditional: true,
                    ..Default::default()
                },
            )
            .unwrap();
            // Second pass, linearised at the state corrected by the first hypothesis.
            let (t2, relin) =
                min_time(|| jcbb_relinearized(&s.model, &s.p, &gate, &opts, 1).unwrap());
            let jc2 = relin.result;
            times2.push(t2);
            hit2 += usize::from(!jc2.is_complete());
            for (k, h) in [&jc.hypothesis, &nn, &uc, &jc2.hypothesis, &ucc]
                .into_iter()
                .enumerate()
            {
                let (r, all) = scene::score(&h.pairing, &s.truth);
                right[k] += r;
                ok[k] += usize::from(all);
            }
        }
        let (tm, t95, tmax) = (
            percentile(&mut times, 0.5),
            percentile(&mut times, 0.95),
            percentile(&mut times, 1.0),
        );
        let (nm, nmax) = (percentile(&mut nodes, 0.5), percentile(&mut nodes, 1.0));
        let (t2m, t295, t2max) = (
            percentile(&mut times2, 0.5),
            percentile(&mut times2, 0.95),
            percentile(&mut times2, 1.0),
        );
        let labels = [
            "JCBB",
            "nearest neighbour",
            "unique candidate (1 state)",
            "jcbb_relinearized (1 extra pass)",
            "unique candidate (conditional rounds)",
        ];
        for (k, label) in labels.iter().enumerate() {
            let timing = if k == 0 {
                format!("{tm:.3} / {t95:.3} / {tmax:.3} | {nm:.0} / {nmax:.0} | {hit}/{runs}")
            } else if k == 3 {
                format!("{t2m:.3} / {t295:.3} / {t2max:.3} | | {hit2}/{runs}")
            } else {
                "| |".to_string()
            };
            println!(
                "| {name} | {label} | {:.1} % | {:.1} % | {timing} |",
                100.0 * ok[k] as f64 / runs as f64,
                100.0 * right[k] as f64 / total as f64
            );
        }
    }
}
