//! The SPmap: an EKF over the robot and every map feature, with full cross-covariances
//! (Castellanos, Montiel, Neira, Tardós 1999, "The SPmap"; the CPS paper, §4).
//!
//! ## State
//!
//! ```text
//! x = [d_R, p_E1, …, p_EN],   C = [C_R  C_RM; C_RMᵀ  C_M]
//! x_WR = x̂_WR ⊕ d_R,   x_WEi = x̂_WEi ⊕ B_Eiᵀ p_Ei        (points: p = (dx, dy); edges: p = (dy, dφ))
//! ```
//!
//! The map is always kept **centred** (`x̂ = 0`): only the locations `x̂_WR`, `x̂_WEi` and the
//! covariance `C` are stored.
//!
//! ## Prediction (O(n))
//!
//! `x̂_WR ← x̂_WR ⊕ û`, `C_R ← F C_R Fᵀ + Q`, `C_RM ← F C_RM` with
//! `F = differential_jacobian(⊖û)` (see [`crate::motion`]); no feature block changes.
//!
//! ## Update with pairings (O(n²) per update)
//!
//! A pairing of an observed entity E (at `x̂_RE` from the robot, covariance `C_E`) with map
//! feature G gives `f̂ + H_R d_R + H_G p_G + G_E p_E ≈ 0` ([`cps_spmodel::Pairing::observed`]).
//! `H` has only two non-zero blocks, so with `m = Σ mᵢ` stacked rows
//!
//! ```text
//! A = C Hᵀ      = C[:, R] H_Rᵀ + C[:, G] H_Gᵀ                       O(n m)
//! S = H A + R   = H_R A[R, :] + H_G A[G, :] + G_E C_E G_Eᵀ           O(m²)
//! S = L Lᵀ,  W = A L⁻ᵀ,  x̂ ← −W L⁻¹ f̂,  C ← C − W Wᵀ                O(n² m), rank m
//! ```
//!
//! (or the Joseph form, [`CovarianceForm::Joseph`]); then every entity is re-centred:
//! `x̂_WE ← x̂_WE ⊕ B_Eᵀ p̂_E`, `C ← J C Jᵀ` with `J = blockdiag(B_E J2⊕{⊖d̂_E, d̂_E} B_Eᵀ)`
//! (robot: a rotation by −dφ of the (x, y) rows; edges: the dy row scaled by cos dφ;
//! points: the identity), one pass over `C`.
//!
//! **Storage and cost.** The covariance is a dense column-major `DMatrix` of which only the
//! lower triangle is kept current. The correction and the centering are fused into one pass
//! over that triangle, in tiles of about 64 columns that stay in cache: the rank-m product
//! of each tile goes through nalgebra's `gemm` (matrixmultiply), the centering rotations
//! are applied while the tile is hot. The full columns of the paired blocks (for `A`) are
//! gathered from the triangle in O(n m). [`SpMap::covariance`] returns a full symmetric
//! copy; the block accessors read the triangle directly.
//!
//! ## New features
//!
//! An unpaired observation becomes feature G with `x̂_WG = x̂_WR ⊕ x̂_RE` and
//! `p_G = J_GR d_R + p_E`, `J_GR = B_E differential_jacobian(⊖x̂_RE)` (the change of
//! reference of [`cps_spmodel::UncertainLocation::compose_uncertain`]):
//!
//! ```text
//! C_GG = J_GR C_R J_GRᵀ + C_E,   C_G,: = J_GR C_R,:      (full cross-covariance, O(n))
//! ```
//!
//! ## Extents
//!
//! Segment extents are not stochastic state: after an update the endpoints of every paired
//! observed segment are projected on the map segment's axis and the union is kept.

use cps_spmodel::{EntityKind, Location, Pairing, Segment, UncertainLocation, j2_compose};
use nalgebra::{DMatrix, DVector, Matrix2, Matrix3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::ekf::{CovarianceForm, UpdateReport, correct_covariance, kalman_gain};
use crate::error::{FilterError, Result, check_cov, check_dim};
use crate::linalg::{DiagBlock, fused_correction, mirror_lower, symmetrize};
use crate::motion::{check_odometry, odometry_jacobian, sym3, to_dyn3};

/// Extent of a segment along its own x axis: abscissas of its endpoints (m), `start ≤ end`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Extent {
    /// Abscissa of the first endpoint (m).
    pub start: f64,
    /// Abscissa of the second endpoint (m).
    pub end: f64,
}

impl Extent {
    /// A validated extent.
    ///
    /// # Errors
    /// [`FilterError::Spmodel`] with `InvalidExtent` if `end < start` or not finite.
    pub fn new(start: f64, end: f64) -> Result<Self> {
        if !(start.is_finite() && end.is_finite()) || end < start {
            return Err(cps_spmodel::SpError::InvalidExtent { start, end }.into());
        }
        Ok(Self { start, end })
    }

    /// Length `end − start` (m).
    pub fn length(&self) -> f64 {
        self.end - self.start
    }
}

/// An entity observed from the robot: its location relative to the robot `x̂_RE`, its kind,
/// the covariance `C_E` of its perturbation, and for segments the extent along its x axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObservedEntity {
    /// Location of the entity relative to the robot, `x̂_RE`.
    pub x_re: Location,
    /// Kind (point or edge for map features; an edge for a ray).
    pub kind: EntityKind,
    /// Covariance `C_E` of the perturbation `p_E` (dof × dof).
    pub cov: DMatrix<f64>,
    /// Extent along the entity's x axis (segments only).
    pub extent: Option<Extent>,
}

impl ObservedEntity {
    /// A validated observation.
    ///
    /// # Errors
    /// Non-finite location, a covariance of the wrong size or not symmetric PSD, an
    /// invalid extent.
    pub fn new(
        x_re: Location,
        kind: EntityKind,
        cov: DMatrix<f64>,
        extent: Option<Extent>,
    ) -> Result<Self> {
        let o = Self {
            x_re,
            kind,
            cov,
            extent,
        };
        o.validate()?;
        Ok(o)
    }

    /// A point seen at `p` (robot frame) with the 2 × 2 covariance `cov` of its coordinates
    /// in the robot frame (the entity frame is aligned with the robot's, φ = 0).
    ///
    /// # Errors
    /// As [`ObservedEntity::new`].
    pub fn point(p: Vector2<f64>, cov: Matrix2<f64>) -> Result<Self> {
        Self::new(
            Location::new(p.x, p.y, 0.0),
            EntityKind::Point,
            DMatrix::from_fn(2, 2, |i, j| cov[(i, j)]),
            None,
        )
    }

    /// A segment given relative to the robot (its edge's `loc` is `x_RE`); a non-zero
    /// perturbation is centred first.
    ///
    /// # Errors
    /// As [`ObservedEntity::new`].
    pub fn from_segment(seg: &Segment) -> Result<Self> {
        let mut e = seg.edge.clone();
        e.center();
        Self::new(e.loc, e.kind, e.cov, Some(Extent::new(seg.start, seg.end)?))
    }

    /// Any uncertain location given relative to the robot (centred first), without extent.
    ///
    /// # Errors
    /// As [`ObservedEntity::new`].
    pub fn from_uncertain(e: &UncertainLocation) -> Result<Self> {
        let mut e = e.clone();
        e.center();
        Self::new(e.loc, e.kind, e.cov, None)
    }

    fn validate(&self) -> Result<()> {
        if !self.x_re.is_finite() {
            return Err(FilterError::NonFinite {
                what: "observed entity location",
            });
        }
        check_cov(&self.cov, self.kind.dof(), "observation covariance C_E")?;
        if let Some(e) = &self.extent {
            Extent::new(e.start, e.end)?;
        }
        Ok(())
    }
}

/// A pairing of an observation with map feature `feature` (an index into the map).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PairingObs {
    /// Index of the map feature G.
    pub feature: usize,
    /// The observed entity E.
    pub observed: ObservedEntity,
}

/// A map feature: its estimated location `x̂_WG` (centred), kind and, for segments, extent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Feature {
    /// Estimated location `x̂_WG`.
    pub loc: Location,
    /// Point or edge.
    pub kind: EntityKind,
    /// Extent along the feature's x axis (segments).
    pub extent: Option<Extent>,
}

/// The innovation of one or more pairings against the map, with the covariance that
/// accounts for all cross-covariances: what an association test needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Innovation {
    /// Constraint value `f̂` (m).
    pub f: DVector<f64>,
    /// Innovation covariance `S = H C Hᵀ + G C_E Gᵀ` (m × m).
    pub s: DMatrix<f64>,
    /// `f̂ᵀ S⁻¹ f̂`.
    pub mahalanobis2: f64,
}

/// Options of the SPmap.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SpMapOptions {
    /// How the covariance correction is computed. Default [`CovarianceForm::Symmetric`]
    /// (`C − W Wᵀ`, one rank-m product); [`CovarianceForm::Joseph`] costs about three.
    pub covariance_form: CovarianceForm,
}

impl Default for SpMapOptions {
    fn default() -> Self {
        Self {
            covariance_form: CovarianceForm::Symmetric,
        }
    }
}

/// The stochastic map of robot and features (see the module docs).
///
/// ```
/// use cps_filters::{ObservedEntity, PairingObs, SpMap};
/// use cps_spmodel::Location;
/// use nalgebra::{Matrix2, Matrix3, Vector2};
/// let mut map = SpMap::new(Location::identity(), Matrix3::zeros()).unwrap();
/// let c = Matrix2::identity() * 1e-4;
/// let g = map.add_feature(&ObservedEntity::point(Vector2::new(2.0, 1.0), c).unwrap()).unwrap();
/// map.predict(Location::new(0.5, 0.0, 0.0), Matrix3::identity() * 1e-4).unwrap();
/// // Seen again, now 1.5 m ahead: both robot and feature get better.
/// let obs = PairingObs { feature: g, observed: ObservedEntity::point(Vector2::new(1.5, 1.0), c).unwrap() };
/// let before = map.robot_cov()[(0, 0)];
/// map.update(&[obs]).unwrap();
/// assert!(map.robot_cov()[(0, 0)] < before);
/// ```
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(try_from = "SpMapData", into = "SpMapData")]
pub struct SpMap {
    robot: Location,
    features: Vec<Feature>,
    offsets: Vec<usize>,
    cov: DMatrix<f64>,
    options: SpMapOptions,
}

impl PartialEq for SpMap {
    /// Equal estimates: locations, features, options and the covariance (its lower
    /// triangle, the half the map keeps).
    fn eq(&self, other: &Self) -> bool {
        let n = self.cov.nrows();
        self.robot == other.robot
            && self.features == other.features
            && self.options == other.options
            && other.cov.nrows() == n
            && (0..n).all(|j| (j..n).all(|i| self.cov[(i, j)] == other.cov[(i, j)]))
    }
}

/// The serialised form of an [`SpMap`] (validated on deserialisation).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpMapData {
    /// `x̂_WR`.
    pub robot: Location,
    /// The features, in state order.
    pub features: Vec<Feature>,
    /// The covariance of `[d_R, p_E1, …]`.
    pub cov: DMatrix<f64>,
    /// Options.
    pub options: SpMapOptions,
}

impl From<SpMap> for SpMapData {
    fn from(mut m: SpMap) -> Self {
        mirror_lower(&mut m.cov);
        Self {
            robot: m.robot,
            features: m.features,
            cov: m.cov,
            options: m.options,
        }
    }
}

impl TryFrom<SpMapData> for SpMap {
    type Error = FilterError;
    fn try_from(d: SpMapData) -> Result<Self> {
        SpMap::from_parts(d.robot, d.features, d.cov, d.options)
    }
}

/// One pairing linearised against the map.
struct Linearized {
    pairing: Pairing,
    off: usize,
    dof: usize,
    noise: DMatrix<f64>,
}

impl SpMap {
    /// A map with only the robot, at `x_wr` with covariance `c_r` (zero if the world frame
    /// is the robot's initial frame).
    ///
    /// # Errors
    /// Non-finite location or an invalid covariance.
    pub fn new(x_wr: Location, c_r: Matrix3<f64>) -> Result<Self> {
        Self::from_parts(x_wr, Vec::new(), to_dyn3(&c_r), SpMapOptions::default())
    }

    /// A map from its parts (e.g. read from disk), validated: the covariance must match the
    /// features' dimensions and be symmetric PSD (an O(n³) check).
    ///
    /// # Errors
    /// Non-finite location, a robot-kind feature, a covariance of the wrong size or not
    /// symmetric PSD.
    pub fn from_parts(
        robot: Location,
        features: Vec<Feature>,
        cov: DMatrix<f64>,
        options: SpMapOptions,
    ) -> Result<Self> {
        if !robot.is_finite() {
            return Err(FilterError::NonFinite {
                what: "robot location",
            });
        }
        let mut offsets = Vec::with_capacity(features.len());
        let mut n = 3;
        for f in &features {
            feature_dof(f.kind)?;
            if !f.loc.is_finite() {
                return Err(FilterError::NonFinite {
                    what: "feature location",
                });
            }
            offsets.push(n);
            n += f.kind.dof();
        }
        check_cov(&cov, n, "map covariance")?;
        Ok(Self {
            robot,
            features,
            offsets,
            cov,
            options,
        })
    }

    /// The same map with other options.
    pub fn with_options(mut self, options: SpMapOptions) -> Self {
        self.options = options;
        self
    }

    /// The options in use.
    pub fn options(&self) -> &SpMapOptions {
        &self.options
    }

    /// Number of features.
    pub fn len(&self) -> usize {
        self.features.len()
    }

    /// True if the map has no features.
    pub fn is_empty(&self) -> bool {
        self.features.is_empty()
    }

    /// Dimension of the state (3 + Σ dof).
    pub fn state_dim(&self) -> usize {
        self.cov.nrows()
    }

    /// Estimated robot location `x̂_WR`.
    pub fn robot(&self) -> Location {
        self.robot
    }

    /// Covariance `C_R` of the robot perturbation `d_R` (robot frame).
    pub fn robot_cov(&self) -> Matrix3<f64> {
        Matrix3::from_fn(|i, j| self.at(i, j))
    }

    /// The robot as an uncertain location (kind `Robot`, centred).
    pub fn robot_entity(&self) -> UncertainLocation {
        UncertainLocation {
            loc: self.robot,
            kind: EntityKind::Robot,
            pert: DVector::zeros(3),
            cov: self.sym_block(0, 0, 3, 3),
        }
    }

    /// The features, in state order.
    pub fn features(&self) -> &[Feature] {
        &self.features
    }

    /// Feature `i`.
    ///
    /// # Errors
    /// [`FilterError::FeatureIndex`].
    pub fn feature(&self, i: usize) -> Result<&Feature> {
        self.features.get(i).ok_or(FilterError::FeatureIndex {
            index: i,
            len: self.features.len(),
        })
    }

    /// Offset of feature `i`'s perturbation in the state vector.
    ///
    /// # Errors
    /// [`FilterError::FeatureIndex`].
    pub fn feature_offset(&self, i: usize) -> Result<usize> {
        self.feature(i)?;
        Ok(self.offsets[i])
    }

    /// Covariance `C_G` of feature `i` (dof × dof).
    ///
    /// # Errors
    /// [`FilterError::FeatureIndex`].
    pub fn feature_cov(&self, i: usize) -> Result<DMatrix<f64>> {
        let (off, dof) = self.block(i)?;
        Ok(self.sym_block(off, off, dof, dof))
    }

    /// Feature `i` as an uncertain location (centred, with its marginal covariance).
    ///
    /// # Errors
    /// [`FilterError::FeatureIndex`].
    pub fn feature_entity(&self, i: usize) -> Result<UncertainLocation> {
        let f = self.feature(i)?;
        Ok(UncertainLocation {
            loc: f.loc,
            kind: f.kind,
            pert: DVector::zeros(f.kind.dof()),
            cov: self.feature_cov(i)?,
        })
    }

    /// Feature `i` as a segment (an edge with its extent; an edge without extent gets the
    /// empty extent [0, 0]).
    ///
    /// # Errors
    /// [`FilterError::FeatureIndex`], or a dimension mismatch if it is a point.
    pub fn segment(&self, i: usize) -> Result<Segment> {
        let e = self.feature_entity(i)?;
        let ext = self.features[i].extent.unwrap_or(Extent {
            start: 0.0,
            end: 0.0,
        });
        Ok(Segment::from_edge(e, ext.start, ext.end)?)
    }

    /// Cross-covariance `C_RG` of the robot (rows) and feature `i` (columns): 3 × dof.
    ///
    /// # Errors
    /// [`FilterError::FeatureIndex`].
    pub fn robot_feature_cross(&self, i: usize) -> Result<DMatrix<f64>> {
        let (off, dof) = self.block(i)?;
        Ok(self.sym_block(0, off, 3, dof))
    }

    /// Cross-covariance of features `i` (rows) and `j` (columns).
    ///
    /// # Errors
    /// [`FilterError::FeatureIndex`].
    pub fn feature_cross(&self, i: usize, j: usize) -> Result<DMatrix<f64>> {
        let (oi, di) = self.block(i)?;
        let (oj, dj) = self.block(j)?;
        Ok(self.sym_block(oi, oj, di, dj))
    }

    /// The whole covariance of `[d_R, p_E1, …, p_EN]` (an O(n²) copy: the map keeps only
    /// its lower triangle up to date; use the block accessors where they suffice).
    pub fn covariance(&self) -> DMatrix<f64> {
        let mut c = self.cov.clone();
        mirror_lower(&mut c);
        c
    }

    /// Entry `(i, j)` of the covariance, read from the lower triangle.
    fn at(&self, i: usize, j: usize) -> f64 {
        if i >= j {
            self.cov[(i, j)]
        } else {
            self.cov[(j, i)]
        }
    }

    /// A block of the covariance, read from the lower triangle.
    fn sym_block(&self, r0: usize, c0: usize, nr: usize, nc: usize) -> DMatrix<f64> {
        DMatrix::from_fn(nr, nc, |i, j| self.at(r0 + i, c0 + j))
    }

    /// Full columns `off..off+dof` of the covariance (n × dof): the part on and below the
    /// diagonal is contiguous, the part above is gathered from the rows.
    fn full_columns(&self, off: usize, dof: usize) -> DMatrix<f64> {
        let n = self.cov.nrows();
        let mut out = DMatrix::zeros(n, dof);
        for j in 0..dof {
            let c = off + j;
            let col = &self.cov.as_slice()[c * n..(c + 1) * n];
            let dst = &mut out.as_mut_slice()[j * n..(j + 1) * n];
            dst[c..].copy_from_slice(&col[c..]);
            for (r, d) in dst.iter_mut().enumerate().take(c) {
                *d = self.cov[(c, r)];
            }
        }
        out
    }

    fn block(&self, i: usize) -> Result<(usize, usize)> {
        let f = self.feature(i)?;
        Ok((self.offsets[i], f.kind.dof()))
    }

    /// Odometric prediction `x̂_WR ← x̂_WR ⊕ u`: only the robot rows and columns of the
    /// covariance change (O(n)). `q` is the covariance of the odometry error in the new
    /// robot frame.
    ///
    /// # Errors
    /// Non-finite odometry or `q` not symmetric PSD; the map is then unchanged.
    pub fn predict(&mut self, u: Location, q: Matrix3<f64>) -> Result<()> {
        check_odometry(&u, &q)?;
        let f = odometry_jacobian(&u);
        let n = self.cov.nrows();
        let c_r = self.robot_cov();
        let new_rr = sym3(&(f * c_r * f.transpose() + q));
        for c in 3..n {
            let v = Vector3::new(self.cov[(c, 0)], self.cov[(c, 1)], self.cov[(c, 2)]);
            let w = f * v;
            for r in 0..3 {
                self.cov[(r, c)] = w[r];
                self.cov[(c, r)] = w[r];
            }
        }
        for i in 0..3 {
            for j in 0..3 {
                self.cov[(i, j)] = new_rr[(i, j)];
            }
        }
        self.robot = self.robot.compose(&u);
        Ok(())
    }

    /// Adds a feature from an observation relative to the robot, with its full
    /// cross-covariance; returns its index.
    ///
    /// # Errors
    /// As [`SpMap::add_features`].
    pub fn add_feature(&mut self, obs: &ObservedEntity) -> Result<usize> {
        self.add_features(std::slice::from_ref(obs))
            .map(|r| r.start)
    }

    /// Adds several features at once (one reallocation of the covariance); returns their
    /// index range.
    ///
    /// # Errors
    /// An invalid observation, or a robot-kind entity; the map is then unchanged.
    pub fn add_features(&mut self, obs: &[ObservedEntity]) -> Result<std::ops::Range<usize>> {
        let first = self.features.len();
        let mut extra = 0;
        for o in obs {
            o.validate()?;
            extra += feature_dof(o.kind)?;
        }
        let n = self.cov.nrows();
        let mut cov = DMatrix::zeros(n + extra, n + extra);
        cov.view_mut((0, 0), (n, n)).copy_from(&self.cov);
        // Rows J_GR C_R,: of every new feature, stacked (extra × n), and J_GR for each.
        let mut jacs = Vec::with_capacity(obs.len());
        let robot_rows = self.full_columns(0, 3); // n × 3
        let mut row = n;
        for o in obs {
            let dof = o.kind.dof();
            let j =
                UncertainLocation::reference_change_jacobian(EntityKind::Robot, &o.x_re, o.kind);
            let cross = &j * robot_rows.transpose(); // dof × n
            cov.view_mut((row, 0), (dof, n)).copy_from(&cross);
            cov.view_mut((0, row), (n, dof))
                .copy_from(&cross.transpose());
            jacs.push((row, j));
            row += dof;
        }
        let c_r = self.sym_block(0, 0, 3, 3);
        for (a, (ra, ja)) in jacs.iter().enumerate() {
            let jc = ja * &c_r;
            for (rb, jb) in jacs.iter().skip(a) {
                let mut blk = &jc * jb.transpose();
                if ra == rb {
                    blk += &obs[a].cov;
                    symmetrize(&mut blk);
                }
                cov.view_mut((*ra, *rb), (blk.nrows(), blk.ncols()))
                    .copy_from(&blk);
                if ra != rb {
                    cov.view_mut((*rb, *ra), (blk.ncols(), blk.nrows()))
                        .copy_from(&blk.transpose());
                }
            }
        }
        for (o, (r, _)) in obs.iter().zip(&jacs) {
            self.features.push(Feature {
                loc: self.robot.compose(&o.x_re),
                kind: o.kind,
                extent: o.extent,
            });
            self.offsets.push(*r);
        }
        self.cov = cov;
        Ok(first..self.features.len())
    }

    /// Removes feature `i` (marginalises it out: its rows and columns are dropped); the
    /// features after it shift down by one. Returns the removed feature.
    ///
    /// # Errors
    /// [`FilterError::FeatureIndex`].
    pub fn remove_feature(&mut self, i: usize) -> Result<Feature> {
        let (off, dof) = self.block(i)?;
        let cov = std::mem::replace(&mut self.cov, DMatrix::zeros(0, 0));
        self.cov = cov.remove_rows(off, dof).remove_columns(off, dof);
        let f = self.features.remove(i);
        self.offsets.remove(i);
        for o in self.offsets.iter_mut().skip(i) {
            *o -= dof;
        }
        Ok(f)
    }

    /// The linearised pairing of an observation with its map feature
    /// ([`cps_spmodel::Pairing::observed`] at the current estimate).
    ///
    /// # Errors
    /// Unknown feature, invalid observation, or an unsupported pairing (point with edge).
    pub fn pairing(&self, obs: &PairingObs) -> Result<Pairing> {
        let f = self.feature(obs.feature)?;
        obs.observed.validate()?;
        Ok(Pairing::observed(
            &self.robot,
            obs.observed.kind,
            &obs.observed.x_re,
            f.kind,
            &f.loc,
        )?)
    }

    fn linearize(&self, obs: &PairingObs) -> Result<Linearized> {
        let pairing = self.pairing(obs)?;
        let (off, dof) = self.block(obs.feature)?;
        let mut noise = &pairing.g_e * &obs.observed.cov * pairing.g_e.transpose();
        symmetrize(&mut noise);
        Ok(Linearized {
            pairing,
            off,
            dof,
            noise,
        })
    }

    /// The innovation of one pairing, `f̂` and `S = H C Hᵀ + G C_E Gᵀ` with the robot–feature
    /// cross-covariance (O(1)): for individual compatibility tests.
    ///
    /// # Errors
    /// As [`SpMap::pairing`]; [`FilterError::NotPositiveDefinite`] if S is singular.
    pub fn innovation(&self, obs: &PairingObs) -> Result<Innovation> {
        let lin = self.linearize(obs)?;
        let p = &lin.pairing;
        let c_rr = self.sym_block(0, 0, 3, 3);
        let c_rg = self.sym_block(0, lin.off, 3, lin.dof);
        let c_gg = self.sym_block(lin.off, lin.off, lin.dof, lin.dof);
        let hr_crg_hg = &p.h_r * c_rg * p.h_g.transpose();
        let mut s = &p.h_r * c_rr * p.h_r.transpose()
            + &hr_crg_hg
            + hr_crg_hg.transpose()
            + &p.h_g * c_gg * p.h_g.transpose()
            + &lin.noise;
        symmetrize(&mut s);
        innovation_from(p.f.clone(), s)
    }

    /// The joint innovation of several pairings (all cross-covariances included), as a
    /// joint-compatibility test needs; O(n m).
    ///
    /// # Errors
    /// As [`SpMap::innovation`].
    pub fn joint_innovation(&self, obs: &[PairingObs]) -> Result<Innovation> {
        let lins = obs
            .iter()
            .map(|o| self.linearize(o))
            .collect::<Result<Vec<_>>>()?;
        let (f, _a, s) = self.stack(&lins);
        innovation_from(f, s)
    }

    /// `f̂`, `A = C Hᵀ` and `S = H A + R` of a batch, touching only the robot and paired
    /// feature blocks of `C`.
    fn stack(&self, lins: &[Linearized]) -> (DVector<f64>, DMatrix<f64>, DMatrix<f64>) {
        let n = self.cov.nrows();
        let total: usize = lins.iter().map(|l| l.pairing.dim()).sum();
        let mut a = DMatrix::zeros(n, total);
        let mut f = DVector::zeros(total);
        let mut row = 0;
        let robot_cols = self.full_columns(0, 3);
        for l in lins {
            let m = l.pairing.dim();
            let feature_cols = self.full_columns(l.off, l.dof);
            let mut cols = a.columns_mut(row, m);
            cols.gemm(1.0, &robot_cols, &l.pairing.h_r.transpose(), 0.0);
            cols.gemm(1.0, &feature_cols, &l.pairing.h_g.transpose(), 1.0);
            f.rows_mut(row, m).copy_from(&l.pairing.f);
            row += m;
        }
        let mut s = DMatrix::zeros(total, total);
        row = 0;
        for l in lins {
            let m = l.pairing.dim();
            let mut rows = s.rows_mut(row, m);
            rows.gemm(1.0, &l.pairing.h_r, &a.rows(0, 3), 0.0);
            rows.gemm(1.0, &l.pairing.h_g, &a.rows(l.off, l.dof), 1.0);
            let mut blk = s.view_mut((row, row), (m, m));
            blk += &l.noise;
            row += m;
        }
        symmetrize(&mut s);
        (f, a, s)
    }

    /// Updates robot and map with a batch of pairings (one joint EKF update, O(n² m)),
    /// re-centres every entity and grows the extents of the paired segments.
    ///
    /// # Errors
    /// Unknown feature, invalid observation, unsupported pairing, or a singular innovation
    /// covariance; the map is then unchanged.
    pub fn update(&mut self, obs: &[PairingObs]) -> Result<UpdateReport> {
        if obs.is_empty() {
            return Ok(UpdateReport {
                dim: 0,
                mahalanobis2: 0.0,
            });
        }
        let lins = obs
            .iter()
            .map(|o| self.linearize(o))
            .collect::<Result<Vec<_>>>()?;
        let (f, a, s) = self.stack(&lins);
        let gain = kalman_gain(&a, &s, &f)?;
        if self.options.covariance_form == CovarianceForm::Joseph {
            // The full-matrix Joseph correction first (its only failure comes before it
            // writes anything; mirroring does not change the kept triangle).
            mirror_lower(&mut self.cov);
            correct_covariance(&mut self.cov, &a, &gain, CovarianceForm::Joseph)?;
        }
        let (diag, blocks) = self.center_locations(&gain.correction);
        let diag = diag.as_deref();
        let bounds = self.boundaries();
        let w = match self.options.covariance_form {
            // One fused pass: C ← J (C − W Wᵀ) Jᵀ.
            CovarianceForm::Symmetric => gain.w,
            // Only the centering is left: C ← J C Jᵀ.
            CovarianceForm::Joseph => DMatrix::zeros(self.cov.nrows(), 0),
        };
        fused_correction(&mut self.cov, &w, diag, &blocks, &bounds);
        let d2 = gain.d2;
        for o in obs {
            self.grow_extent(o);
        }
        Ok(UpdateReport {
            dim: f.len(),
            mahalanobis2: d2,
        })
    }

    /// Folds the estimated perturbations `delta` into the locations and returns the
    /// centering Jacobian `J = diag(d) · blockdiag(blocks)`: the diagonal blocks (edges:
    /// diag(cos dφ, 1); points: the identity) as the vector `d` (None if all ones), the
    /// others (the robot's rotation by −dφ) as blocks. The covariance is then mapped to
    /// `J C Jᵀ` by the caller.
    // Exact comparisons with 1 and 0 on purpose: only exact identities are skipped.
    #[allow(clippy::float_cmp)]
    fn center_locations(&mut self, delta: &DVector<f64>) -> (Option<Vec<f64>>, Vec<DiagBlock>) {
        let n = self.cov.nrows();
        let mut blocks = Vec::new();
        let mut diag: Option<Vec<f64>> = None;
        let d_r = Location::new(delta[0], delta[1], delta[2]);
        self.robot = self.robot.compose(&d_r);
        let j_r = j2_compose(&d_r.inverse(), &d_r);
        if j_r != Matrix3::identity() {
            blocks.push(DiagBlock {
                off: 0,
                dof: 3,
                j: j_r,
            });
        }
        for (f, &off) in self.features.iter_mut().zip(&self.offsets) {
            let rows = f.kind.rows();
            let mut v = [0.0; 3];
            for (r, &c) in rows.iter().enumerate() {
                v[c] = delta[off + r];
            }
            let d = Location::new(v[0], v[1], v[2]);
            f.loc = f.loc.compose(&d);
            let jf = j2_compose(&d.inverse(), &d);
            let mut jb = Matrix3::zeros();
            let mut diagonal = true;
            for (a, &ra) in rows.iter().enumerate() {
                for (b, &rb) in rows.iter().enumerate() {
                    jb[(a, b)] = jf[(ra, rb)];
                    diagonal &= a == b || jb[(a, b)] == 0.0;
                }
            }
            if diagonal {
                for a in 0..rows.len() {
                    if jb[(a, a)] != 1.0 {
                        diag.get_or_insert_with(|| vec![1.0; n])[off + a] = jb[(a, a)];
                    }
                }
            } else {
                blocks.push(DiagBlock {
                    off,
                    dof: rows.len(),
                    j: jb,
                });
            }
        }
        (diag, blocks)
    }

    /// State indices where the entity blocks start (robot at 0).
    fn boundaries(&self) -> Vec<usize> {
        std::iter::once(0)
            .chain(self.offsets.iter().copied())
            .collect()
    }

    fn grow_extent(&mut self, obs: &PairingObs) {
        let Some(ext) = obs.observed.extent else {
            return;
        };
        let Some(f) = self.features.get_mut(obs.feature) else {
            return;
        };
        if f.kind != EntityKind::Edge || obs.observed.kind != EntityKind::Edge {
            return;
        }
        let x_we = self.robot.compose(&obs.observed.x_re);
        let a = f
            .loc
            .inverse_transform_point(&x_we.transform_point(&Vector2::new(ext.start, 0.0)));
        let b = f
            .loc
            .inverse_transform_point(&x_we.transform_point(&Vector2::new(ext.end, 0.0)));
        let (lo, hi) = (a.x.min(b.x), a.x.max(b.x));
        f.extent = Some(match f.extent {
            Some(e) => Extent {
                start: e.start.min(lo),
                end: e.end.max(hi),
            },
            None => Extent { start: lo, end: hi },
        });
    }
}

/// The dof of a map feature kind (points and edges only).
fn feature_dof(kind: EntityKind) -> Result<usize> {
    match kind {
        EntityKind::Point | EntityKind::Edge => Ok(kind.dof()),
        EntityKind::Robot => Err(FilterError::UnsupportedFeatureKind { kind }),
    }
}

fn innovation_from(f: DVector<f64>, s: DMatrix<f64>) -> Result<Innovation> {
    check_dim(s.nrows(), f.len(), "innovation covariance")?;
    let chol = s
        .clone()
        .cholesky()
        .ok_or(FilterError::NotPositiveDefinite {
            what: "innovation covariance S",
        })?;
    let mahalanobis2 = f.dot(&chol.solve(&f));
    Ok(Innovation { f, s, mahalanobis2 })
}
