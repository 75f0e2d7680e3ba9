//! Scoring of segmented scans against the exact truth of [`crate::testset`].
//!
//! Matching rules (the same for every figure):
//!
//! - A **true piece** is a maximal run of consecutive beams whose ray hits one surface (beams
//!   replaced by a spurious return or a mixed pixel do not end the run: the surface is still
//!   there), with at least [`Rules::min_beams`] (10) returns from that surface and a visible
//!   extent of at least [`Rules::min_length`] (0.5 m).
//! - A segment **matches** a surface when `|Δρ| < 5 cm` and `|Δα| < 2°` against the
//!   surface's line; it **detects** a true piece of that surface when, projected on the
//!   surface's line, it covers at least 50 % of the piece's visible extent.
//! - **TPR** = detected true pieces / true pieces. **Strict precision** = segments that match
//!   a surface with at least 50 % of their own extent on that surface (between its
//!   endpoints) / all segments: a segment across a door opening, onto a neighbouring face, or
//!   on a phantom arc at the maximum range counts as false.
//! - **σΔρ, σΔα, NEES**: over the segments that detect a true piece, their (ρ, α) error
//!   against the true line; NEES = `Δᵀ C⁻¹ Δ` with the segment's (ρ, α) covariance (2 dof,
//!   mean 2 when the covariance is honest).
//! - A true **corner** is eligible when each of its two surfaces has a true piece that
//!   reaches within [`Rules::corner_visible`] of the corner (so both walls are eligible and
//!   the corner is seen); it is found by a corner feature within [`Rules::corner_radius`].
//! - A true **door frame** (jamb) is eligible when its wall piece is a true piece that ends
//!   within [`Rules::corner_visible`] of it; found by a door-frame feature within
//!   [`Rules::door_radius`].

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

use cps_spmodel::normalize_angle;

use crate::segmentation::{FeatureKind, ScanFeatures};
use crate::testset::{BeamTruth, TruthScan};

/// Thresholds of the matching rules.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Rules {
    /// Fewest returns on a true piece. Default 10.
    pub min_beams: usize,
    /// Shortest visible extent of a true piece (m). Default 0.5.
    pub min_length: f64,
    /// Largest |Δρ| of a match (m). Default 0.05.
    pub max_drho: f64,
    /// Largest |Δα| of a match (rad). Default 2°.
    pub max_dalpha: f64,
    /// Overlap needed (fraction). Default 0.5.
    pub min_overlap: f64,
    /// A corner or jamb is seen when a true piece ends within this of it (m). Default 0.1.
    pub corner_visible: f64,
    /// A corner is found by a corner feature within this (m). Default 0.05.
    pub corner_radius: f64,
    /// A door frame is found by a door-frame feature within this (m). Default 0.1.
    pub door_radius: f64,
}

impl Default for Rules {
    fn default() -> Self {
        Self {
            min_beams: 10,
            min_length: 0.5,
            max_drho: 0.05,
            max_dalpha: 2f64.to_radians(),
            min_overlap: 0.5,
            corner_visible: 0.1,
            corner_radius: 0.05,
            door_radius: 0.1,
        }
    }
}

/// Accumulated scores.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Score {
    /// Scans scored.
    pub scans: usize,
    /// True pieces, and detected ones.
    pub pieces: usize,
    /// Detected true pieces.
    pub detected: usize,
    /// True pieces with two or more spurious returns inside, and detected ones.
    pub pieces_multi_spurious: usize,
    /// Detected of [`Score::pieces_multi_spurious`].
    pub detected_multi_spurious: usize,
    /// Segments, and those matching a surface (strict).
    pub segments: usize,
    /// Strictly correct segments.
    pub correct: usize,
    /// Segments on a phantom arc (most of their points are no-return codes).
    pub phantom: usize,
    /// (Δρ, Δα, NEES, length) of the segments that detect a true piece.
    pub errors: Vec<[f64; 4]>,
    /// Eligible corners, concave / convex, and found ones.
    pub corners_concave: usize,
    /// Found concave corners.
    pub found_concave: usize,
    /// Eligible convex corners.
    pub corners_convex: usize,
    /// Found convex corners.
    pub found_convex: usize,
    /// Position error (m) and NEES of every found corner.
    pub corner_errors: Vec<[f64; 2]>,
    /// Corner features not within the radius of any true corner.
    pub corner_false: usize,
    /// Corner features.
    pub corner_features: usize,
    /// Eligible jambs and found ones.
    pub jambs: usize,
    /// Found jambs.
    pub found_jambs: usize,
    /// Beams dropped by the segmenter, and the true no-return beams.
    pub dropped: usize,
    /// True no-return beams.
    pub no_return: usize,
}

fn mean_std(v: impl Iterator<Item = f64> + Clone) -> (f64, f64) {
    let n = v.clone().count().max(1) as f64;
    let m = v.clone().sum::<f64>() / n;
    let var = v.map(|x| (x - m).powi(2)).sum::<f64>() / n;
    (m, var.sqrt())
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

impl Score {
    /// Adds another score.
    pub fn add(&mut self, o: &Score) {
        self.scans += o.scans;
        self.pieces += o.pieces;
        self.detected += o.detected;
        self.pieces_multi_spurious += o.pieces_multi_spurious;
        self.detected_multi_spurious += o.detected_multi_spurious;
        self.segments += o.segments;
        self.correct += o.correct;
        self.phantom += o.phantom;
        self.errors.extend_from_slice(&o.errors);
        self.corners_concave += o.corners_concave;
        self.found_concave += o.found_concave;
        self.corners_convex += o.corners_convex;
        self.found_convex += o.found_convex;
        self.corner_errors.extend_from_slice(&o.corner_errors);
        self.corner_false += o.corner_false;
        self.corner_features += o.corner_features;
        self.jambs += o.jambs;
        self.found_jambs += o.found_jambs;
        self.dropped += o.dropped;
        self.no_return += o.no_return;
    }
    /// Detected / true pieces.
    pub fn tpr(&self) -> f64 {
        self.detected as f64 / self.pieces.max(1) as f64
    }
    /// Strictly correct / all segments.
    pub fn precision(&self) -> f64 {
        self.correct as f64 / self.segments.max(1) as f64
    }
    /// Standard deviations of Δρ (m) and Δα (rad).
    pub fn sigmas(&self) -> (f64, f64) {
        (
            mean_std(self.errors.iter().map(|e| e[0])).1,
            mean_std(self.errors.iter().map(|e| e[1])).1,
        )
    }
    /// The same over segments at least `min_len` long.
    pub fn sigmas_longer(&self, min_len: f64) -> (f64, f64) {
        let it = self.errors.iter().filter(move |e| e[3] >= min_len);
        (
            mean_std(it.clone().map(|e| e[0])).1,
            mean_std(it.map(|e| e[1])).1,
        )
    }
    /// Mean NEES of (ρ, α).
    pub fn mean_nees(&self) -> f64 {
        mean_std(self.errors.iter().map(|e| e[2])).0
    }
    /// Recall of all eligible corners.
    pub fn corner_recall(&self) -> f64 {
        (self.found_concave + self.found_convex) as f64
            / (self.corners_concave + self.corners_convex).max(1) as f64
    }
    /// Median position error of the found corners (m).
    pub fn corner_median_error(&self) -> f64 {
        median(self.corner_errors.iter().map(|e| e[0]).collect())
    }
    /// Mean NEES of the found corners' positions (2 dof).
    pub fn corner_mean_nees(&self) -> f64 {
        mean_std(self.corner_errors.iter().map(|e| e[1])).0
    }
    /// Recall of eligible jambs.
    pub fn door_recall(&self) -> f64 {
        self.found_jambs as f64 / self.jambs.max(1) as f64
    }
}

struct Piece {
    surface: usize,
    /// Visible extent along the surface (abscissa from its endpoint a).
    t0: f64,
    t1: f64,
    spurious: usize,
}

/// Scores one segmented scan against its truth.
pub fn score(truth: &TruthScan, f: &ScanFeatures, rules: &Rules) -> Score {
    let mut sc = Score {
        scans: 1,
        segments: f.segments.len(),
        dropped: f.dropped,
        no_return: truth
            .beams
            .iter()
            .filter(|b| **b == BeamTruth::NoReturn)
            .count(),
        ..Default::default()
    };
    let surf = &truth.surfaces;
    let x_rs = truth.scan.x_rs;
    let o = x_rs.translation();
    let dir = |k: usize| (surf[k].b - surf[k].a).normalize();
    let along = |k: usize, p: &Vector2<f64>| (p - surf[k].a).dot(&dir(k));
    // The exact hit point of beam i on surface k.
    let hit = |i: usize, k: usize| -> Option<Vector2<f64>> {
        let th = x_rs.phi + truth.scan.angle(i);
        let u = Vector2::new(th.cos(), th.sin());
        let d = surf[k].b - surf[k].a;
        let den = u.x * d.y - u.y * d.x;
        if den.abs() < 1e-15 {
            return None;
        }
        let ao = surf[k].a - o;
        let t = (ao.x * d.y - ao.y * d.x) / den;
        (t > 0.0).then(|| o + u * t)
    };
    // True pieces.
    let mut pieces: Vec<Piece> = Vec::new();
    let n = truth.beams.len();
    let mut i = 0;
    while i < n {
        let Some(k) = truth.beams[i].surface() else {
            i += 1;
            continue;
        };
        let mut j = i;
        let (mut returns, mut spurious) = (0usize, 0usize);
        let (mut t0, mut t1) = (f64::INFINITY, f64::NEG_INFINITY);
        while j < n && truth.beams[j].surface() == Some(k) {
            match truth.beams[j] {
                BeamTruth::Surface(_) => returns += 1,
                BeamTruth::Spurious(_) => spurious += 1,
                _ => {}
            }
            if let Some(p) = hit(j, k) {
                let t = along(k, &p);
                t0 = t0.min(t);
                t1 = t1.max(t);
            }
            j += 1;
        }
        if returns >= rules.min_beams && t1 - t0 >= rules.min_length {
            pieces.push(Piece {
                surface: k,
                t0,
                t1,
                spurious,
            });
        }
        i = j;
    }
    // Segments against surfaces.
    let lines: Vec<(f64, f64)> = surf.iter().map(|s| s.line()).collect();
    let mut detected = vec![false; pieces.len()];
    for s in &f.segments {
        let (pa, pb) = s.endpoints();
        // Phantom: most supporting beams are no-return codes in truth.
        let nr = (s.first..=s.last)
            .filter(|&k| truth.beams[f.points[k].beam] == BeamTruth::NoReturn)
            .count();
        if 2 * nr > s.last + 1 - s.first {
            sc.phantom += 1;
        }
        let mut correct = false;
        let mut best: Option<[f64; 4]> = None;
        for (k, &(rho, alpha)) in lines.iter().enumerate() {
            let mut dr = s.line.rho - rho;
            let mut da = normalize_angle(s.line.alpha - alpha);
            if s.line.rho.abs() < 0.05 && da.abs() > std::f64::consts::FRAC_PI_2 {
                // A line through the sensor: (ρ, α) ≡ (−ρ, α + π).
                dr = -s.line.rho - rho;
                da = normalize_angle(da + std::f64::consts::PI);
            }
            if dr.abs() >= rules.max_drho || da.abs() >= rules.max_dalpha {
                continue;
            }
            let (ta, tb) = (along(k, &pa), along(k, &pb));
            let (lo, hi) = (ta.min(tb), ta.max(tb));
            let len_k = (surf[k].b - surf[k].a).norm();
            let on = (hi.min(len_k) - lo.max(0.0)).max(0.0);
            if on >= rules.min_overlap * (hi - lo) {
                correct = true;
            }
            let mut detects = false;
            for (pi, p) in pieces.iter().enumerate() {
                if p.surface != k {
                    continue;
                }
                let ov = (hi.min(p.t1) - lo.max(p.t0)).max(0.0);
                if ov >= rules.min_overlap * (p.t1 - p.t0) {
                    detected[pi] = true;
                    detects = true;
                }
            }
            if detects && best.is_none() {
                let e = Vector2::new(dr, da);
                let nees = s
                    .line
                    .cov
                    .try_inverse()
                    .map_or(f64::INFINITY, |ci| (e.transpose() * ci * e)[(0, 0)]);
                best = Some([dr, da, nees, s.length()]);
            }
        }
        if correct {
            sc.correct += 1;
        }
        if let Some(e) = best {
            sc.errors.push(e);
        }
    }
    sc.pieces = pieces.len();
    sc.detected = detected.iter().filter(|d| **d).count();
    for (p, d) in pieces.iter().zip(&detected) {
        if p.spurious >= 2 {
            sc.pieces_multi_spurious += 1;
            if *d {
                sc.detected_multi_spurious += 1;
            }
        }
    }
    // Corners and jambs.
    let reaches = |k: usize, q: &Vector2<f64>| {
        let tq = along(k, q);
        pieces.iter().any(|p| {
            p.surface == k && (tq - p.t0).abs().min((tq - p.t1).abs()) <= rules.corner_visible
        })
    };
    let corner_feats: Vec<_> = f
        .features
        .iter()
        .filter(|pf| pf.kind != FeatureKind::DoorFrame)
        .collect();
    sc.corner_features = corner_feats.len();
    for pf in &corner_feats {
        let p = pf.position();
        if !truth
            .corners
            .iter()
            .any(|c| (c.position - p).norm() <= rules.corner_radius)
        {
            sc.corner_false += 1;
        }
    }
    for c in &truth.corners {
        let [ka, kb] = c.surfaces;
        if !(reaches(ka, &c.position) && reaches(kb, &c.position)) {
            continue;
        }
        // Concave (seen from inside, a room corner) when the sensor lies inside the wedge
        // the two surfaces span from the corner; convex (a box corner) otherwise.
        let away = |k: usize| {
            let s = &surf[k];
            let far = if (s.a - c.position).norm() > (s.b - c.position).norm() {
                s.a
            } else {
                s.b
            };
            far - c.position
        };
        let (ea, eb) = (away(ka), away(kb));
        let w = o - c.position;
        let cr = |u: &Vector2<f64>, v: &Vector2<f64>| u.x * v.y - u.y * v.x;
        let sgn = cr(&ea, &eb).signum();
        let concave = cr(&ea, &w) * sgn > 0.0 && cr(&w, &eb) * sgn > 0.0;
        let found = corner_feats
            .iter()
            .map(|pf| (pf.position() - c.position, pf.covariance()))
            .filter(|(d, _)| d.norm() <= rules.corner_radius)
            .min_by(|a, b| a.0.norm().total_cmp(&b.0.norm()));
        if concave {
            sc.corners_concave += 1;
        } else {
            sc.corners_convex += 1;
        }
        if let Some((d, cov)) = found {
            if concave {
                sc.found_concave += 1;
            } else {
                sc.found_convex += 1;
            }
            let nees = cov
                .try_inverse()
                .map_or(f64::INFINITY, |ci| (d.transpose() * ci * d)[(0, 0)]);
            sc.corner_errors.push([d.norm(), nees]);
        }
    }
    for jb in &truth.jambs {
        if !reaches(jb.wall, &jb.position) {
            continue;
        }
        sc.jambs += 1;
        if f.features.iter().any(|pf| {
            pf.kind == FeatureKind::DoorFrame
                && (pf.position() - jb.position).norm() <= rules.door_radius
        }) {
            sc.found_jambs += 1;
        }
    }
    sc
}
