//! A ready-made [`PairingModel`] for SPmodel entities observed from a robot
//! (Castellanos et al. 1999, §2–3; DESIGN.md appendix): points, edges (laser segments,
//! lines) and projection rays, paired with map points and edges by
//! [`cps_spmodel::Pairing::observed`]:
//!
//! ```text
//! f̂ = B_EG x̂_EG,   x̂_EG = ⊖x̂_RE ⊕ ⊖x̂_WR ⊕ x̂_WG
//! f ≈ f̂ + H_R d_R + H_G p_G + G_E p_E
//! ```
//!
//! The state holds the robot perturbation `d_R` at [`EntityModel::robot_offset`] and, for a
//! SLAM map, each feature's `p_G` at [`MapFeature::offset`]. A feature *not* in the state
//! (an a priori map measured independently, as in the monocular EIF) contributes through
//! `y = (p_E, p_G)`, `G = [G_E  H_G]`, `C_y = diag(C_E, C_G)`.
//!
//! **Pre-gate.** For any PSD `S`, `D² = fᵀS⁻¹f ≥ |f|² / λ_max(S) ≥ |f|² / tr S`, and
//! `tr(J C Jᵀ) ≤ vᵀ |C| v` with `v` the column norms of `J`. The column norms of the
//! pairing Jacobians are bounded from `x̂_RG` and `x̂_EG` alone (J2⊕ is a rotation; `J1⊕{0,t}`
//! has columns `(1, 0, 0)`, `(0, 1, 0)`, `(−t_y, t_x, 1)`), so a pair with
//! `|f̂|² > χ²_{m,α} · Σ vᵀ|C|v` fails the gate for certain, found with a few trigonometric
//! operations and no matrix product.

use cps_spmodel::{EntityKind, Location, Pairing, SpError, UncertainLocation, pairing_rows};
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use crate::{AssocError, ChiSquareGate, Linearization, PairingModel, Result, StateBlock};

/// A map feature: its uncertain location in the world and where (if anywhere) its
/// perturbation lives in the state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapFeature {
    /// `L_WG` (centred). Its covariance is used only when `offset` is `None`.
    pub entity: UncertainLocation,
    /// First state index of `p_G` (SLAM map), or `None` for a feature outside the state
    /// (a priori map), whose own covariance then counts as measurement noise.
    pub offset: Option<usize>,
}

impl MapFeature {
    /// A feature whose perturbation is in the state at `offset`.
    pub fn in_state(entity: UncertainLocation, offset: usize) -> Self {
        Self {
            entity,
            offset: Some(offset),
        }
    }

    /// A feature outside the state, with its own covariance.
    pub fn a_priori(entity: UncertainLocation) -> Self {
        Self {
            entity,
            offset: None,
        }
    }
}

/// Options of [`EntityModel`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct EntityModelOptions {
    /// For an edge (ray) observation paired with a map point, require the point in front
    /// of the ray's origin (`x_EG > 0`), as a projection ray does. Default `true`.
    pub require_in_front: bool,
    /// Use the conservative pre-gate (see the module docs). Default `true`.
    pub pre_gate: bool,
}

impl Default for EntityModelOptions {
    fn default() -> Self {
        Self {
            require_in_front: true,
            pre_gate: true,
        }
    }
}

/// Observations of SPmodel entities from a robot, against a map of entities.
///
/// The two uses in this project:
/// * monocular EIF: state = robot only (`state_dim = 3`, `robot_offset = Some(0)`),
///   observations = projection rays (`EntityKind::Edge` at the camera, along the bearing,
///   covariance of `(dy, dφ)`), features = a priori map points ([`MapFeature::a_priori`]);
/// * SPmap EKF: state = robot + every feature (`robot_offset = Some(0)`, feature k at
///   `3 + 2k`), observations = laser segments (`EntityKind::Edge`), features = map
///   segments ([`MapFeature::in_state`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EntityModel {
    /// The robot's estimated location `x̂_WR`.
    pub x_wr: Location,
    /// First state index of the robot perturbation `d_R` (3 components), or `None` when
    /// the robot location is known exactly.
    pub robot_offset: Option<usize>,
    /// The observations `L_RE`, relative to the robot (centred).
    pub observations: Vec<UncertainLocation>,
    /// The map.
    pub features: Vec<MapFeature>,
    /// Dimension of the state.
    pub state_dim: usize,
    /// Options.
    pub options: EntityModelOptions,
}

impl EntityModel {
    /// Builds and checks a model.
    ///
    /// # Errors
    /// [`AssocError::InvalidModel`] if a state offset reaches beyond `state_dim`, or an
    /// entity is not centred (`p̂ ≠ 0`); [`AssocError::NonFinite`] for a non-finite
    /// location.
    pub fn new(
        x_wr: Location,
        robot_offset: Option<usize>,
        observations: Vec<UncertainLocation>,
        features: Vec<MapFeature>,
        state_dim: usize,
    ) -> Result<Self> {
        if !x_wr.is_finite() {
            return Err(AssocError::NonFinite {
                what: "robot location",
                observation: None,
                feature: None,
            });
        }
        if robot_offset.is_some_and(|o| o + 3 > state_dim) {
            return Err(AssocError::InvalidModel {
                what: "robot block beyond the state",
                index: 0,
            });
        }
        for (i, o) in observations.iter().enumerate() {
            if o.pert.iter().any(|v| *v != 0.0) {
                return Err(AssocError::InvalidModel {
                    what: "observation not centred",
                    index: i,
                });
            }
        }
        for (j, f) in features.iter().enumerate() {
            if f.entity.pert.iter().any(|v| *v != 0.0) {
                return Err(AssocError::InvalidModel {
                    what: "feature not centred",
                    index: j,
                });
            }
            if f.offset
                .is_some_and(|o| o + f.entity.kind.dof() > state_dim)
            {
                return Err(AssocError::InvalidModel {
                    what: "feature block beyond the state",
                    index: j,
                });
            }
        }
        Ok(Self {
            x_wr,
            robot_offset,
            observations,
            features,
            state_dim,
            options: EntityModelOptions::default(),
        })
    }

    /// The same model with other options.
    pub fn with_options(mut self, options: EntityModelOptions) -> Self {
        self.options = options;
        self
    }

    /// The same scene at the state `x̂ ⊕ δ`: the robot at `x̂_WR ⊕ d_R` and every feature
    /// in the state at `x̂_WG ⊕ B_Gᵀ p_G` (the linearisation point for
    /// [`crate::Relinearized`]).
    ///
    /// # Errors
    /// [`AssocError::DimensionMismatch`] if `delta` is not of dimension `state_dim`;
    /// [`AssocError::InvalidModel`] if a state block lies beyond the state.
    pub fn shifted(&self, delta: &nalgebra::DVector<f64>) -> Result<EntityModel> {
        if delta.len() != self.state_dim {
            return Err(AssocError::DimensionMismatch {
                what: "state correction",
                expected: self.state_dim,
                found: delta.len(),
            });
        }
        let bad_offset = self.robot_offset.is_some_and(|o| o + 3 > self.state_dim)
            || self.features.iter().any(|f| {
                f.offset
                    .is_some_and(|o| o + f.entity.kind.dof() > self.state_dim)
            });
        if bad_offset {
            return Err(AssocError::InvalidModel {
                what: "state block beyond the state",
                index: 0,
            });
        }
        let mut out = self.clone();
        if let Some(r0) = self.robot_offset {
            let d = Location::new(delta[r0], delta[r0 + 1], delta[r0 + 2]);
            out.x_wr = self.x_wr.compose(&d);
        }
        for f in &mut out.features {
            if let Some(g0) = f.offset {
                let k = f.entity.kind;
                let d = UncertainLocation::differential(k, &delta.rows(g0, k.dof()).into_owned());
                f.entity.loc = f.entity.loc.compose(&d);
            }
        }
        Ok(out)
    }

    /// The SPmodel pairing of observation i with feature j (unlinearised form), or `None`
    /// for kinds that do not pair.
    ///
    /// # Errors
    /// [`AssocError::Model`] for non-finite locations.
    pub fn pairing(&self, i: usize, j: usize) -> Result<Option<Pairing>> {
        let (o, f) = self.get(i, j)?;
        match Pairing::observed(&self.x_wr, o.kind, &o.loc, f.entity.kind, &f.entity.loc) {
            Ok(p) => Ok(Some(p)),
            Err(SpError::UnsupportedPairing { .. }) => Ok(None),
            Err(source) => Err(AssocError::Model {
                observation: i,
                feature: j,
                source,
            }),
        }
    }

    fn get(&self, i: usize, j: usize) -> Result<(&UncertainLocation, &MapFeature)> {
        match (self.observations.get(i), self.features.get(j)) {
            (Some(o), Some(f)) => Ok((o, f)),
            _ => Err(AssocError::InvalidPairing {
                observation: i,
                feature: j,
                reason: "index out of range",
            }),
        }
    }
}

/// Per-observation part of the pre-gate: `x̂_ER = ⊖x̂_RE` with its rotation.
struct ObsPre<'a> {
    o: &'a UncertainLocation,
    x_er: Location,
    c: f64,
    s: f64,
}

impl<'a> ObsPre<'a> {
    fn new(o: &'a UncertainLocation) -> Self {
        let x_er = o.loc.inverse();
        Self {
            o,
            x_er,
            c: x_er.phi.cos(),
            s: x_er.phi.sin(),
        }
    }
}

/// Per-feature part of the pre-gate: `x̂_RG` and the state (and a priori) part of the bound
/// on `tr S`, which depends on the feature only.
struct FeaturePre {
    kind: EntityKind,
    x_rg: Location,
    bound: f64,
}

impl EntityModel {
    /// The per-feature part of the pre-gate, or `None` if an offset is out of range (the
    /// full test then reports it).
    fn feature_pre(&self, f: &MapFeature, p: &DMatrix<f64>) -> Option<FeaturePre> {
        let x_rg = self.x_wr.relative(&f.entity.loc);
        // Column norms: H_R (1, 1, √(1+|t_RG|²)); H_G ≤ 1 each.
        let t_rg = x_rg.x * x_rg.x + x_rg.y * x_rg.y;
        let dof_g = f.entity.kind.dof();
        let mut bound = 0.0;
        let mut idx: [(usize, f64); 6] = [(0, 0.0); 6];
        let mut k = 0;
        if let Some(r0) = self.robot_offset {
            idx[0] = (r0, 1.0);
            idx[1] = (r0 + 1, 1.0);
            idx[2] = (r0 + 2, (1.0 + t_rg).sqrt());
            k = 3;
        }
        if let Some(g0) = f.offset {
            for c in 0..dof_g.min(3) {
                idx[k] = (g0 + c, 1.0);
                k += 1;
            }
        } else {
            bound += weighted_abs(&f.entity.cov, &[1.0; 3][..dof_g.min(3)]);
        }
        for &(a, va) in &idx[..k] {
            for &(b, vb) in &idx[..k] {
                bound += p.get((a, b))?.abs() * va * vb;
            }
        }
        Some(FeaturePre {
            kind: f.entity.kind,
            x_rg,
            bound,
        })
    }

    /// The pre-gate of one pair from its two precomputed parts.
    fn pair_passes(&self, op: &ObsPre<'_>, fp: &FeaturePre, gate: &ChiSquareGate) -> bool {
        let ek = op.o.kind;
        let Ok(rows) = pairing_rows(ek, fp.kind) else {
            return true;
        };
        // x̂_EG = x̂_ER ⊕ x̂_RG.
        let (xr, yr) = (fp.x_rg.x, fp.x_rg.y);
        let x = op.x_er.x + op.c * xr - op.s * yr;
        let y = op.x_er.y + op.s * xr + op.c * yr;
        if self.options.require_in_front
            && ek == EntityKind::Edge
            && fp.kind == EntityKind::Point
            && x <= 0.0
        {
            return false;
        }
        let v = [
            x,
            y,
            cps_spmodel::normalize_angle(op.x_er.phi + fp.x_rg.phi),
        ];
        let f2: f64 = rows.iter().map(|&r| v[r] * v[r]).sum();
        // G_E: selected columns of (1, 1, √(1+|t_EG|²)).
        let t_eg = x * x + y * y;
        let mut ve = [0.0; 3];
        let de = ek.rows().len();
        for (r, &c) in ek.rows().iter().enumerate() {
            ve[r] = if c == 2 { (1.0 + t_eg).sqrt() } else { 1.0 };
        }
        let bound = fp.bound + weighted_abs(&op.o.cov, &ve[..de]);
        let thr = gate.threshold(rows.len());
        // NaN keeps the pair (the full test reports it).
        f2.is_nan() || bound.is_nan() || f2 <= thr * bound * (1.0 + 1e-9)
    }
}

/// `vᵀ |C| v` (an upper bound of `tr(J C Jᵀ)` when `v` bounds the column norms of J).
fn weighted_abs(c: &DMatrix<f64>, v: &[f64]) -> f64 {
    let mut s = 0.0;
    for (a, va) in v.iter().enumerate() {
        for (b, vb) in v.iter().enumerate() {
            if let Some(x) = c.get((a, b)) {
                s += x.abs() * va * vb;
            }
        }
    }
    s
}

impl PairingModel for EntityModel {
    fn num_observations(&self) -> usize {
        self.observations.len()
    }

    fn num_features(&self) -> usize {
        self.features.len()
    }

    fn state_dim(&self) -> usize {
        self.state_dim
    }

    fn pre_gate(&self, i: usize, j: usize, p: &DMatrix<f64>, gate: &ChiSquareGate) -> bool {
        if !self.options.pre_gate || p.nrows() != self.state_dim || p.ncols() != self.state_dim {
            return true;
        }
        let (Some(o), Some(f)) = (self.observations.get(i), self.features.get(j)) else {
            return true; // let linearize report the error
        };
        match self.feature_pre(f, p) {
            Some(fp) => self.pair_passes(&ObsPre::new(o), &fp, gate),
            None => true,
        }
    }

    fn pre_gate_all(
        &self,
        observations: &[usize],
        p: &DMatrix<f64>,
        gate: &ChiSquareGate,
    ) -> Vec<Vec<usize>> {
        let nf = self.features.len();
        if !self.options.pre_gate || p.nrows() != self.state_dim || p.ncols() != self.state_dim {
            return observations.iter().map(|_| (0..nf).collect()).collect();
        }
        // Per-feature work once, shared by all observations.
        let feats: Vec<Option<FeaturePre>> = self
            .features
            .iter()
            .map(|f| self.feature_pre(f, p))
            .collect();
        observations
            .iter()
            .map(|&i| {
                let Some(o) = self.observations.get(i) else {
                    return (0..nf).collect();
                };
                let op = ObsPre::new(o);
                feats
                    .iter()
                    .enumerate()
                    .filter(|(_, fp)| fp.as_ref().is_none_or(|fp| self.pair_passes(&op, fp, gate)))
                    .map(|(j, _)| j)
                    .collect()
            })
            .collect()
    }

    fn linearize(&self, i: usize, j: usize) -> Result<Option<Linearization>> {
        let (o, feat) = self.get(i, j)?;
        let Some(pr) = self.pairing(i, j)? else {
            return Ok(None);
        };
        if self.options.require_in_front
            && o.kind == EntityKind::Edge
            && feat.entity.kind == EntityKind::Point
            && !pr.in_front()
        {
            return Ok(None);
        }
        let mut h = Vec::with_capacity(2);
        if let Some(r0) = self.robot_offset {
            h.push(StateBlock::new(r0, pr.h_r.clone()));
        }
        let (g, c_y) = match feat.offset {
            Some(g0) => {
                h.push(StateBlock::new(g0, pr.h_g.clone()));
                (pr.g_e.clone(), o.cov.clone())
            }
            None => {
                let (m, de, dg) = (pr.dim(), pr.g_e.ncols(), pr.h_g.ncols());
                let mut g = DMatrix::zeros(m, de + dg);
                g.view_mut((0, 0), (m, de)).copy_from(&pr.g_e);
                g.view_mut((0, de), (m, dg)).copy_from(&pr.h_g);
                let mut c = DMatrix::zeros(de + dg, de + dg);
                c.view_mut((0, 0), (de, de)).copy_from(&o.cov);
                c.view_mut((de, de), (dg, dg)).copy_from(&feat.entity.cov);
                (g, c)
            }
        };
        Ok(Some(Linearization { f: pr.f, h, g, c_y }))
    }
}
