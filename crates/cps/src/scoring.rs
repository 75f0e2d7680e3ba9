//! Scoring an estimated trajectory against a reference that is known only at some steps
//! (real logs: the corrected poses of a SLAM back end), in two ways.
//!
//! **Relative-pose metric** (Kümmerle et al. 2009, "On measuring the accuracy of SLAM
//! algorithms", Autonomous Robots 27:397–407, §3, with the corrected log standing in for the
//! hand-checked relations): for consecutive reference steps (i, j),
//!
//! ```text
//! δ_ref = ⊖x_i^ref ⊕ x_j^ref,   δ_est = ⊖x̂_i ⊕ x̂_j
//! e_t = ‖(δ_est − δ_ref)_xy‖,   e_φ = |δφ_est − δφ_ref|   (angle normalised)
//! ```
//!
//! and the mean and (population) standard deviation of `e_t` and `e_φ` over the pairs. The metric
//! needs no common frame: estimate and reference may live in different world frames.
//!
//! **ATE after rigid alignment**: the SE(2) transform `T = (R(θ), t)` minimising
//! `Σ ‖x_ref − (R x̂ + t)‖²` over the reference steps' positions (the closed-form 2D case of
//! Horn 1987 / Umeyama 1991, without scale: θ = atan2(Σ p̂ × p, Σ p̂ · p) over the centred
//! positions, t = p̄ − R p̂̄), then the RMS of the position residuals and of the heading
//! residuals `φ_ref − (φ̂ + θ)`. Written here rather than taken from a crate: it is ten lines
//! and the 2D closed form needs no SVD.

use cps_spmodel::{Location, normalize_angle};
use serde::{Deserialize, Serialize};

use crate::eval::StepEstimate;

/// The three fast turns of the MIT CSAIL log where the corrected (`GMapping`) reference is
/// wrong by 11–20° (issue 11): step windows `[first, last]` (raw scan indices). A pair of
/// reference steps with both ends inside one window is a "bad pair".
pub const MIT_CSAIL_BAD_WINDOWS: [(usize, usize); 3] = [(262, 269), (1729, 1741), (1887, 1898)];

/// The error of one pair of consecutive reference steps.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PairError {
    /// Index of the pair (0 = the first two reference steps).
    pub pair: usize,
    /// Step of the first reference.
    pub from: usize,
    /// Step of the second reference.
    pub to: usize,
    /// Translational error `‖(δ_est − δ_ref)_xy‖` (m).
    pub translation: f64,
    /// Rotational error `|δφ_est − δφ_ref|` (rad).
    pub rotation: f64,
    /// Length of the reference motion `‖δ_ref,xy‖` (m).
    pub reference_length: f64,
}

/// Mean and standard deviation of the relative-pose errors over a set of pairs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct RelativeSummary {
    /// Number of pairs.
    pub pairs: usize,
    /// Mean translational error (m).
    pub mean_translation: f64,
    /// Standard deviation of the translational error (m).
    pub std_translation: f64,
    /// Mean rotational error (rad).
    pub mean_rotation: f64,
    /// Standard deviation of the rotational error (rad).
    pub std_rotation: f64,
    /// Largest translational error (m).
    pub max_translation: f64,
    /// Largest rotational error (rad).
    pub max_rotation: f64,
}

/// Absolute trajectory error after the best rigid (SE(2)) alignment.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AteSummary {
    /// Number of reference steps used.
    pub steps: usize,
    /// RMS position error after alignment (m).
    pub rms_position: f64,
    /// Largest position error after alignment (m).
    pub max_position: f64,
    /// RMS heading error after alignment (rad).
    pub rms_heading: f64,
    /// The alignment `x_ref ≈ T ⊕ x̂` (the estimate's world frame in the reference's).
    pub alignment: Location,
}

/// The relative-pose errors of consecutive reference pairs: the steps of `estimates` that
/// carry a `truth`, taken in order, each paired with the next one. `pose` picks the pose to
/// score from a step (e.g. `|s| s.estimate` or `|s| s.odometry`).
pub fn relative_errors_by(
    estimates: &[StepEstimate],
    pose: impl Fn(&StepEstimate) -> Location,
) -> Vec<PairError> {
    let refs: Vec<(&StepEstimate, Location)> = estimates
        .iter()
        .filter_map(|s| s.truth.map(|t| (s, t)))
        .collect();
    refs.windows(2)
        .enumerate()
        .map(|(pair, w)| {
            let (a, ta) = w[0];
            let (b, tb) = w[1];
            let d_ref = ta.relative(&tb);
            let d_est = pose(a).relative(&pose(b));
            PairError {
                pair,
                from: a.step,
                to: b.step,
                translation: (d_est.x - d_ref.x).hypot(d_est.y - d_ref.y),
                rotation: normalize_angle(d_est.phi - d_ref.phi).abs(),
                reference_length: d_ref.x.hypot(d_ref.y),
            }
        })
        .collect()
}

/// [`relative_errors_by`] of the estimated poses.
pub fn relative_errors(estimates: &[StepEstimate]) -> Vec<PairError> {
    relative_errors_by(estimates, |s| s.estimate)
}

/// Whether a pair lies inside one of the step windows (both ends in `[first, last]`).
pub fn in_windows(p: &PairError, windows: &[(usize, usize)]) -> bool {
    windows
        .iter()
        .any(|&(a, b)| p.from >= a && p.to <= b && p.from <= b && p.to >= a)
}

/// Mean, standard deviation and maximum of the errors of the pairs not inside `exclude`
/// (see [`in_windows`]); all zero for no pairs.
pub fn summarize(errors: &[PairError], exclude: &[(usize, usize)]) -> RelativeSummary {
    let kept: Vec<&PairError> = errors.iter().filter(|p| !in_windows(p, exclude)).collect();
    if kept.is_empty() {
        return RelativeSummary::default();
    }
    let n = kept.len() as f64;
    let stats = |f: &dyn Fn(&PairError) -> f64| {
        let mean = kept.iter().map(|p| f(p)).sum::<f64>() / n;
        let var = kept.iter().map(|p| (f(p) - mean).powi(2)).sum::<f64>() / n;
        let max = kept.iter().map(|p| f(p)).fold(0.0, f64::max);
        (mean, var.sqrt(), max)
    };
    let (mt, st, xt) = stats(&|p| p.translation);
    let (mr, sr, xr) = stats(&|p| p.rotation);
    RelativeSummary {
        pairs: kept.len(),
        mean_translation: mt,
        std_translation: st,
        mean_rotation: mr,
        std_rotation: sr,
        max_translation: xt,
        max_rotation: xr,
    }
}

/// The rigid transform `T` (as a location) minimising `Σ ‖p_ref − T(p̂)‖²` over point pairs
/// `(p̂, p_ref)`; `None` for no pairs.
#[allow(clippy::type_complexity)]
pub fn rigid_alignment(pairs: &[((f64, f64), (f64, f64))]) -> Option<Location> {
    if pairs.is_empty() {
        return None;
    }
    let n = pairs.len() as f64;
    let (mut ce, mut cr) = ((0.0, 0.0), (0.0, 0.0));
    for &(e, r) in pairs {
        ce = (ce.0 + e.0 / n, ce.1 + e.1 / n);
        cr = (cr.0 + r.0 / n, cr.1 + r.1 / n);
    }
    let (mut dot, mut cross) = (0.0, 0.0);
    for &(e, r) in pairs {
        let (ex, ey) = (e.0 - ce.0, e.1 - ce.1);
        let (rx, ry) = (r.0 - cr.0, r.1 - cr.1);
        dot += ex * rx + ey * ry;
        cross += ex * ry - ey * rx;
    }
    let th = if dot == 0.0 && cross == 0.0 {
        0.0
    } else {
        cross.atan2(dot)
    };
    let (s, c) = th.sin_cos();
    Some(Location::new(
        cr.0 - (c * ce.0 - s * ce.1),
        cr.1 - (s * ce.0 + c * ce.1),
        th,
    ))
}

/// The ATE of the pose picked by `pose` at the reference steps after rigid alignment;
/// `None` if no step has a reference.
pub fn ate_by(
    estimates: &[StepEstimate],
    pose: impl Fn(&StepEstimate) -> Location,
) -> Option<AteSummary> {
    let refs: Vec<(Location, Location)> = estimates
        .iter()
        .filter_map(|s| s.truth.map(|t| (pose(s), t)))
        .collect();
    let t = rigid_alignment(
        &refs
            .iter()
            .map(|(e, r)| ((e.x, e.y), (r.x, r.y)))
            .collect::<Vec<_>>(),
    )?;
    let n = refs.len() as f64;
    let (mut sp, mut sh, mut mp) = (0.0, 0.0, 0.0f64);
    for (e, r) in &refs {
        let a = t.compose(e);
        let d = (a.x - r.x).hypot(a.y - r.y);
        sp += d * d;
        mp = mp.max(d);
        sh += normalize_angle(r.phi - a.phi).powi(2);
    }
    Some(AteSummary {
        steps: refs.len(),
        rms_position: (sp / n).sqrt(),
        max_position: mp,
        rms_heading: (sh / n).sqrt(),
        alignment: t,
    })
}

/// [`ate_by`] of the estimated poses.
pub fn ate(estimates: &[StepEstimate]) -> Option<AteSummary> {
    ate_by(estimates, |s| s.estimate)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use approx::assert_abs_diff_eq;
    use nalgebra::Matrix3;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn step(k: usize, est: Location, truth: Option<Location>) -> StepEstimate {
        StepEstimate {
            step: k,
            time: k as f64,
            estimate: est,
            cov: Matrix3::identity(),
            truth,
            odometry: est,
        }
    }

    fn circle(n: usize) -> Vec<Location> {
        (0..n)
            .map(|k| {
                let t = k as f64 * 0.2;
                Location::new(3.0 * t.cos(), 2.0 * t.sin(), t + 1.0)
            })
            .collect()
    }

    #[test]
    fn relative_metric_is_frame_free() {
        // The estimate is the reference seen from another world frame: zero error.
        let t = Location::new(5.0, -2.0, 2.5);
        let refs = circle(30);
        let est: Vec<StepEstimate> = refs
            .iter()
            .enumerate()
            .map(|(k, r)| step(k, t.compose(r), (k % 3 == 0).then_some(*r)))
            .collect();
        let errs = relative_errors(&est);
        assert_eq!(errs.len(), 9);
        assert_eq!((errs[0].from, errs[0].to), (0, 3));
        let s = summarize(&errs, &[]);
        assert_abs_diff_eq!(s.mean_translation, 0.0, epsilon = 1e-12);
        assert_abs_diff_eq!(s.mean_rotation, 0.0, epsilon = 1e-12);
        let a = ate(&est).unwrap();
        assert_abs_diff_eq!(a.rms_position, 0.0, epsilon = 1e-9);
        assert_abs_diff_eq!(a.rms_heading, 0.0, epsilon = 1e-9);
        // The alignment is the inverse of the frame change.
        let back = a.alignment.compose(&t);
        assert_abs_diff_eq!(back.x, 0.0, epsilon = 1e-9);
        assert_abs_diff_eq!(back.y, 0.0, epsilon = 1e-9);
        assert_abs_diff_eq!(normalize_angle(back.phi), 0.0, epsilon = 1e-9);
    }

    #[test]
    fn relative_metric_measures_a_known_error() {
        // A constant extra motion (0.1, 0, 0.02 rad) at each pair's end, seen in the first
        // frame: e_t = ‖R(δφ_ref)·… ‖ — check against a direct computation.
        let refs = circle(6);
        let bump = Location::new(0.1, -0.05, 0.02);
        let est: Vec<StepEstimate> = refs
            .iter()
            .enumerate()
            .map(|(k, r)| {
                let e = if k % 2 == 1 { r.compose(&bump) } else { *r };
                step(k, e, Some(*r))
            })
            .collect();
        let errs = relative_errors(&est);
        assert_eq!(errs.len(), 5);
        for p in &errs {
            let d_ref = refs[p.from].relative(&refs[p.to]);
            let d_est = est[p.from].estimate.relative(&est[p.to].estimate);
            let dx = d_est.x - d_ref.x;
            let dy = d_est.y - d_ref.y;
            assert_abs_diff_eq!(p.translation, dx.hypot(dy), epsilon = 1e-12);
            assert_abs_diff_eq!(p.rotation, 0.02, epsilon = 1e-12);
            assert!(p.translation > 0.05);
        }
        let s = summarize(&errs, &[]);
        assert_abs_diff_eq!(s.mean_rotation, 0.02, epsilon = 1e-12);
        assert_abs_diff_eq!(s.std_rotation, 0.0, epsilon = 1e-12);
    }

    #[test]
    fn summary_statistics_and_exclusion() {
        let errs: Vec<PairError> = [(0, 5, 0.1), (5, 9, 0.3), (9, 12, 0.2), (12, 20, 1.0)]
            .iter()
            .enumerate()
            .map(|(pair, &(from, to, e))| PairError {
                pair,
                from,
                to,
                translation: e,
                rotation: e / 10.0,
                reference_length: 1.0,
            })
            .collect();
        let all = summarize(&errs, &[]);
        assert_eq!(all.pairs, 4);
        assert_abs_diff_eq!(all.mean_translation, 0.4, epsilon = 1e-12);
        // population std of (0.1, 0.3, 0.2, 1.0): mean 0.4, deviations² 0.09 0.01 0.04 0.36
        assert_abs_diff_eq!(all.std_translation, (0.5f64 / 4.0).sqrt(), epsilon = 1e-12);
        assert_abs_diff_eq!(all.max_translation, 1.0, epsilon = 1e-12);
        // Exclude the last pair (12–20) and a window that holds no whole pair (6–10).
        let some = summarize(&errs, &[(12, 20), (6, 10)]);
        assert_eq!(some.pairs, 3);
        assert_abs_diff_eq!(some.mean_translation, 0.2, epsilon = 1e-12);
        assert_abs_diff_eq!(some.mean_rotation, 0.02, epsilon = 1e-12);
        assert_eq!(summarize(&[], &[]), RelativeSummary::default());
    }

    #[test]
    fn mit_windows_hold_the_reference_pairs_of_the_bad_turns() {
        let p = |from, to| PairError {
            pair: 0,
            from,
            to,
            translation: 0.0,
            rotation: 0.0,
            reference_length: 0.0,
        };
        assert!(in_windows(&p(262, 264), &MIT_CSAIL_BAD_WINDOWS));
        assert!(in_windows(&p(264, 269), &MIT_CSAIL_BAD_WINDOWS));
        assert!(!in_windows(&p(256, 262), &MIT_CSAIL_BAD_WINDOWS));
        assert!(!in_windows(&p(269, 275), &MIT_CSAIL_BAD_WINDOWS));
        assert!(in_windows(&p(1893, 1898), &MIT_CSAIL_BAD_WINDOWS));
    }

    #[test]
    fn alignment_recovers_a_rigid_transform_under_noise() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let t = Location::new(-1.5, 4.0, -2.0);
        let refs = circle(200);
        let mut est = Vec::new();
        for (k, r) in refs.iter().enumerate() {
            // x_ref = T ⊕ x̂  ⇒  x̂ = ⊖T ⊕ x_ref, plus 1 cm noise.
            let e = t.inverse().compose(r);
            let n = Location::new(
                rng.random_range(-0.01..0.01),
                rng.random_range(-0.01..0.01),
                0.0,
            );
            est.push(step(
                k,
                Location::new(e.x + n.x, e.y + n.y, e.phi),
                Some(*r),
            ));
        }
        let a = ate(&est).unwrap();
        assert!(a.rms_position < 0.01, "{a:?}");
        assert_abs_diff_eq!(a.alignment.x, t.x, epsilon = 0.01);
        assert_abs_diff_eq!(a.alignment.y, t.y, epsilon = 0.01);
        assert_abs_diff_eq!(
            normalize_angle(a.alignment.phi - t.phi),
            0.0,
            epsilon = 0.005
        );
        assert!(a.rms_heading < 0.005);
        assert!(ate(&[step(0, t, None)]).is_none());
    }
}
