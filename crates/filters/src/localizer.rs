//! Robot localisation against an a priori map with the (iterated) EIF: the monocular
//! experiment of the CPS paper, §3 (the state is the perturbation vector of the robot
//! location `d_R`; the partial observation `y_k` is the perturbation vector of the edge E,
//! `p_E`; they are related by `f_k(x, y_k) = 0`).
//!
//! The state is the robot perturbation `d` around `x̂_WR` (3 × 3 covariance `C_R`). A
//! pairing of an observed entity E (e.g. a projection ray, an edge seen from the robot at
//! `x̂_RE`, covariance `C_E`) with a map entity G (at `x̂_WG`, covariance `C_G`, independent
//! of the robot) linearised at `xⱼ = x̂_WR ⊕ dⱼ` gives
//!
//! ```text
//! f̂ + H_R J (d − dⱼ) + [G_E  H_G] [p_E; p_G] ≈ 0,   J = J2⊕{⊖dⱼ, dⱼ}
//! S = G_E C_E G_Eᵀ + H_G C_G H_Gᵀ                     (the map's own uncertainty is noise)
//! ```
//!
//! and the EIF ([`crate::eif`]) sums `Hᵀ S⁻¹ H` over the pairings of a round, re-linearising
//! until the correction is below the tolerance. After the update the robot is centred:
//! `x̂_WR ← x̂_WR ⊕ d̂`, `C_R ← J C J ᵀ`, `J = J2⊕{⊖d̂, d̂}`.
//!
//! **Rounds.** The paper fuses pairings "round by round": the unique-candidate pairings
//! found with the current estimate are fused, then the remaining observations are tested
//! again against the corrected estimate, until none has a unique candidate. Call
//! [`RobotEif::innovation`] for the tests and [`RobotEif::update`] once per round; each round
//! uses the previous posterior as prior (observations are independent, so this equals
//! fusing all of them at once, up to linearisation).

use cps_spmodel::{EntityKind, Location, Pairing, UncertainLocation, j2_compose};
use nalgebra::{DMatrix, DVector, Matrix3};
use serde::{Deserialize, Serialize};

use crate::eif::{IteratedOptions, eif_update_iterated};
use crate::error::{FilterError, Result, check_cov};
use crate::measurement::ImplicitMeasurement;
use crate::motion::{predict_robot, sym3, to_dyn3};
use crate::spmap::{Innovation, ObservedEntity};
use crate::state::InformationState;

/// A pairing of an observation with an a priori map entity (not part of the state).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapPairingObs {
    /// The observed entity E, relative to the robot.
    pub observed: ObservedEntity,
    /// The map entity G in the world with its covariance `C_G` (centred before use).
    pub map: UncertainLocation,
}

/// What an EIF update did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EifReport {
    /// Pairings fused.
    pub pairings: usize,
    /// Linearisations done.
    pub iterations: usize,
    /// Norm of the last correction step.
    pub last_step: f64,
    /// The correction applied, `⊖x̂_WR,old ⊕ x̂_WR,new` (in the old robot frame).
    pub correction: Location,
}

/// The robot location estimated with the EIF against an a priori map.
///
/// ```
/// use cps_filters::{IteratedOptions, MapPairingObs, ObservedEntity, RobotEif};
/// use cps_spmodel::{EntityKind, Location, UncertainLocation};
/// use nalgebra::{DMatrix, Matrix3};
/// let mut eif = RobotEif::new(Location::new(0.05, -0.03, 0.02), Matrix3::identity() * 1e-2).unwrap();
/// // Rays (edges along the viewing direction) from the robot origin towards known corners.
/// let corners = [(3.0, 0.0), (2.0, 2.0), (2.0, -2.0), (0.0, 3.0)];
/// let obs: Vec<_> = corners.iter().map(|&(x, y)| {
///     let ray = Location::new(0.0, 0.0, f64::atan2(y, x)); // seen from the true pose (0, 0, 0)
///     let c_e = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![1e-8, 1e-6]));
///     MapPairingObs {
///         observed: ObservedEntity::new(ray, EntityKind::Edge, c_e, None).unwrap(),
///         map: UncertainLocation::exact(Location::new(x, y, 0.0), EntityKind::Point),
///     }
/// }).collect();
/// eif.update(&obs, &IteratedOptions::default()).unwrap();
/// assert!(eif.robot().distance(&Location::identity()) < 1e-3);
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobotEif {
    x_wr: Location,
    cov: Matrix3<f64>,
}

impl RobotEif {
    /// The robot at `x_wr` with covariance `cov` of its perturbation (robot frame).
    ///
    /// # Errors
    /// Non-finite location or an invalid covariance.
    pub fn new(x_wr: Location, cov: Matrix3<f64>) -> Result<Self> {
        if !x_wr.is_finite() {
            return Err(FilterError::NonFinite {
                what: "robot location",
            });
        }
        check_cov(&to_dyn3(&cov), 3, "robot covariance")?;
        Ok(Self { x_wr, cov })
    }

    /// Estimated robot location `x̂_WR`.
    pub fn robot(&self) -> Location {
        self.x_wr
    }

    /// Covariance of the robot perturbation.
    pub fn cov(&self) -> Matrix3<f64> {
        self.cov
    }

    /// The robot as an uncertain location (kind `Robot`).
    pub fn robot_entity(&self) -> UncertainLocation {
        UncertainLocation {
            loc: self.x_wr,
            kind: EntityKind::Robot,
            pert: DVector::zeros(3),
            cov: to_dyn3(&self.cov),
        }
    }

    /// Odometric prediction (see [`crate::predict_robot`]).
    ///
    /// # Errors
    /// Non-finite odometry or an invalid `q`; the estimate is then unchanged.
    pub fn predict(&mut self, u: Location, q: Matrix3<f64>) -> Result<()> {
        let (x, c) = predict_robot(&self.x_wr, &self.cov, &u, &q)?;
        self.x_wr = x;
        self.cov = c;
        Ok(())
    }

    /// The pairing linearised at the current estimate.
    ///
    /// # Errors
    /// Invalid observation or map entity, or an unsupported pairing.
    pub fn pairing(&self, obs: &MapPairingObs) -> Result<Pairing> {
        let obs = &centred(obs)?;
        Ok(Pairing::observed(
            &self.x_wr,
            obs.observed.kind,
            &obs.observed.x_re,
            obs.map.kind,
            &obs.map.loc,
        )?)
    }

    /// The innovation `f̂` and `S = H_R C_R H_Rᵀ + G_E C_E G_Eᵀ + H_G C_G H_Gᵀ` of a pairing,
    /// for the compatibility test on the relative location.
    ///
    /// # Errors
    /// As [`RobotEif::pairing`]; a singular `S`.
    pub fn innovation(&self, obs: &MapPairingObs) -> Result<Innovation> {
        let obs = &centred(obs)?;
        let p = self.pairing(obs)?;
        let c_r = to_dyn3(&self.cov);
        let mut s = &p.h_r * c_r * p.h_r.transpose() + noise(&p, obs);
        crate::linalg::symmetrize(&mut s);
        let chol = s
            .clone()
            .cholesky()
            .ok_or(FilterError::NotPositiveDefinite {
                what: "innovation covariance S",
            })?;
        let mahalanobis2 = p.f.dot(&chol.solve(&p.f));
        Ok(Innovation {
            f: p.f,
            s,
            mahalanobis2,
        })
    }

    /// Fuses a round of pairings with the iterated EIF (`opts`; [`IteratedOptions::single`]
    /// for the plain EIF) and centres the robot.
    ///
    /// # Errors
    /// Invalid input; a singular measurement noise; [`FilterError::NotConverged`] (with the
    /// best estimate of the perturbation). On error the estimate is unchanged.
    pub fn update(&mut self, obs: &[MapPairingObs], opts: &IteratedOptions) -> Result<EifReport> {
        if obs.is_empty() {
            return Ok(EifReport {
                pairings: 0,
                iterations: 0,
                last_step: 0.0,
                correction: Location::identity(),
            });
        }
        let obs = obs.iter().map(centred).collect::<Result<Vec<_>>>()?;
        let chol = self
            .cov
            .cholesky()
            .ok_or(FilterError::NotPositiveDefinite {
                what: "robot covariance",
            })?;
        let prior = InformationState {
            info_matrix: to_dyn3(&sym3(&chol.inverse())),
            info_vector: DVector::zeros(3),
        };
        let x_hat = self.x_wr;
        let model = |d: &DVector<f64>| -> Result<Vec<ImplicitMeasurement>> {
            let d_loc = Location::new(d[0], d[1], d[2]);
            let x_j = x_hat.compose(&d_loc);
            let j = to_dyn3(&j2_compose(&d_loc.inverse(), &d_loc));
            obs.iter()
                .map(|o| {
                    let p = Pairing::observed(
                        &x_j,
                        o.observed.kind,
                        &o.observed.x_re,
                        o.map.kind,
                        &o.map.loc,
                    )?;
                    let h = &p.h_r * &j;
                    // G = [G_E H_G], C = blockdiag(C_E, C_G).
                    let (de, dg) = (p.g_e.ncols(), p.h_g.ncols());
                    let m = p.dim();
                    let mut g = DMatrix::zeros(m, de + dg);
                    g.columns_mut(0, de).copy_from(&p.g_e);
                    g.columns_mut(de, dg).copy_from(&p.h_g);
                    let mut c = DMatrix::zeros(de + dg, de + dg);
                    c.view_mut((0, 0), (de, de)).copy_from(&o.observed.cov);
                    c.view_mut((de, de), (dg, dg)).copy_from(&o.map.cov);
                    // The constraint at dⱼ, linearised in d: f̂ + H (d − dⱼ).
                    Ok(ImplicitMeasurement {
                        f: p.f,
                        h,
                        g,
                        c_y: c,
                    })
                })
                .collect()
        };
        let res = eif_update_iterated(&prior, &DVector::zeros(3), &model, opts)?;
        let d_hat = Location::new(res.state.mean[0], res.state.mean[1], res.state.mean[2]);
        let j = j2_compose(&d_hat.inverse(), &d_hat);
        let p = Matrix3::from_fn(|i, k| res.state.cov[(i, k)]);
        self.x_wr = x_hat.compose(&d_hat);
        self.cov = sym3(&(j * p * j.transpose()));
        Ok(EifReport {
            pairings: obs.len(),
            iterations: res.iterations,
            last_step: res.last_step,
            correction: x_hat.relative(&self.x_wr),
        })
    }
}

/// `G_E C_E G_Eᵀ + H_G C_G H_Gᵀ`.
fn noise(p: &Pairing, obs: &MapPairingObs) -> DMatrix<f64> {
    &p.g_e * &obs.observed.cov * p.g_e.transpose() + &p.h_g * &obs.map.cov * p.h_g.transpose()
}

/// A validated copy with the map entity centred (a non-zero `p̂_G` is folded into `x̂_WG`).
fn centred(o: &MapPairingObs) -> Result<MapPairingObs> {
    validate_obs(o)?;
    let mut c = o.clone();
    if c.map.pert.iter().any(|v| *v != 0.0) {
        c.map.center();
    }
    Ok(c)
}

fn validate_obs(o: &MapPairingObs) -> Result<()> {
    if !o.observed.x_re.is_finite() {
        return Err(FilterError::NonFinite {
            what: "observed entity location",
        });
    }
    check_cov(
        &o.observed.cov,
        o.observed.kind.dof(),
        "observation covariance C_E",
    )?;
    if !o.map.loc.is_finite() || o.map.pert.iter().any(|v| !v.is_finite()) {
        return Err(FilterError::NonFinite {
            what: "map entity location",
        });
    }
    if o.map.pert.len() != o.map.kind.dof() {
        return Err(FilterError::DimensionMismatch {
            what: "map entity perturbation",
            expected: o.map.kind.dof(),
            found: o.map.pert.len(),
        });
    }
    check_cov(&o.map.cov, o.map.kind.dof(), "map entity covariance C_G")
}
