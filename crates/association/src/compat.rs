//! Individual compatibility (Castellanos et al. 1999, §4; Bar-Shalom & Fortmann 1988):
//!
//! ```text
//! S_ij  = H_ij P H_ijᵀ + G_ij C_y G_ijᵀ
//! D²_ij = f̂_ijᵀ S_ij⁻¹ f̂_ij   ≤ χ²_{m,α}   ⇔   observation i is compatible with feature j
//! ```
//!
//! and the joint Mahalanobis distance of a hypothesis `ℋ = {(i₁,j₁) … (i_k,j_k)}`
//! (Neira & Tardós 2001, §III), whose pairings are correlated through the state:
//!
//! ```text
//! f_ℋ = [f̂_{i₁j₁}; …; f̂_{i_kj_k}],   S_ℋ = H_ℋ P H_ℋᵀ + blockdiag(G C_y Gᵀ),   D²_ℋ = f_ℋᵀ S_ℋ⁻¹ f_ℋ
//! ```

use nalgebra::{Cholesky, DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::{AssocError, ChiSquareGate, Linearization, PairingModel, Result};

/// `Σ_a Σ_b H_a P[a, b] H_bᵀ` for two block-sparse Jacobians (the covariance between two
/// constraint values through the state).
pub fn state_cross_covariance(
    a: &Linearization,
    b: &Linearization,
    p: &DMatrix<f64>,
) -> DMatrix<f64> {
    let mut out = DMatrix::zeros(a.dim(), b.dim());
    for ba in &a.h {
        for bb in &b.h {
            let pab = p.view((ba.offset, bb.offset), (ba.width(), bb.width()));
            out += &ba.block * pab * bb.block.transpose();
        }
    }
    out
}

/// The innovation covariance `S = H P Hᵀ + G C_y Gᵀ` of one pairing.
///
/// # Errors
/// [`AssocError::DimensionMismatch`] if P is not `state_dim × state_dim`, or what
/// [`Linearization::validate`] reports; [`AssocError::NonFinite`] if S is not finite
/// (NaN in the blocks of P used).
pub fn innovation_covariance(
    lin: &Linearization,
    p: &DMatrix<f64>,
    i: usize,
    j: usize,
) -> Result<DMatrix<f64>> {
    let n = p.nrows();
    if p.ncols() != n {
        return Err(AssocError::DimensionMismatch {
            what: "state covariance (square)",
            expected: n,
            found: p.ncols(),
        });
    }
    lin.validate(n, i, j)?;
    let mut s = state_cross_covariance(lin, lin, p);
    s += &lin.g * &lin.c_y * lin.g.transpose();
    // Exact symmetry (the blocks of P need not be exactly symmetric).
    let m = s.nrows();
    for r in 0..m {
        for c in (r + 1)..m {
            let v = 0.5 * (s[(r, c)] + s[(c, r)]);
            s[(r, c)] = v;
            s[(c, r)] = v;
        }
    }
    if s.iter().any(|v| !v.is_finite()) {
        return Err(AssocError::NonFinite {
            what: "innovation covariance (state covariance P)",
            observation: Some(i),
            feature: Some(j),
        });
    }
    Ok(s)
}

/// The Mahalanobis distance `D² = fᵀ S⁻¹ f` and `S` of one pairing.
///
/// # Errors
/// As [`innovation_covariance`]; [`AssocError::Singular`] if S is not positive definite.
pub fn mahalanobis(
    lin: &Linearization,
    p: &DMatrix<f64>,
    i: usize,
    j: usize,
) -> Result<(f64, DMatrix<f64>)> {
    let s = innovation_covariance(lin, p, i, j)?;
    let chol = Cholesky::new(s.clone()).ok_or(AssocError::Singular {
        observation: i,
        feature: j,
    })?;
    let d2 = lin.f.dot(&chol.solve(&lin.f));
    Ok((d2, s))
}

/// An individually compatible feature of one observation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Candidate {
    /// Feature index.
    pub feature: usize,
    /// `D²` of the pairing.
    pub d2: f64,
    /// The linearised pairing.
    pub lin: Linearization,
    /// Its innovation covariance `S` (m × m).
    pub s: DMatrix<f64>,
}

/// The individual compatibility of every observation with every feature: for each
/// observation, its compatible features sorted by increasing `D²`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CompatibilityMatrix {
    /// `candidates[i]`: compatible features of observation i, by increasing `D²`.
    pub candidates: Vec<Vec<Candidate>>,
    /// Number of features of the model.
    pub num_features: usize,
    /// Dimension of the state the covariances refer to.
    pub state_dim: usize,
    /// Pairs dropped by the model's pre-gate.
    pub pre_gated: usize,
    /// Pairs linearised and tested with the full `D²`.
    pub tested: usize,
    /// Pairs the model declared geometrically impossible.
    pub impossible: usize,
    /// The significance level of the gate.
    pub alpha: f64,
}

impl CompatibilityMatrix {
    /// Tests every observation against every feature (pre-gate, then `D² ≤ χ²_{m,α}`).
    ///
    /// ```
    /// use cps_association::{ChiSquareGate, CompatibilityMatrix, Linearization, PairingModel, StateBlock};
    /// use nalgebra::{DMatrix, DVector};
    /// /// Scalar readings z_i of a 1-D state x against known features c_j: f = z − (x + c).
    /// struct Ruler { z: Vec<f64>, c: Vec<f64> }
    /// impl PairingModel for Ruler {
    ///     fn num_observations(&self) -> usize { self.z.len() }
    ///     fn num_features(&self) -> usize { self.c.len() }
    ///     fn state_dim(&self) -> usize { 1 }
    ///     fn linearize(&self, i: usize, j: usize) -> cps_association::Result<Option<Linearization>> {
    ///         Ok(Some(Linearization {
    ///             f: DVector::from_element(1, self.z[i] - self.c[j]),
    ///             h: vec![StateBlock::new(0, DMatrix::from_element(1, 1, -1.0))],
    ///             g: DMatrix::from_element(1, 1, 1.0),
    ///             c_y: DMatrix::from_element(1, 1, 0.01),
    ///         }))
    ///     }
    /// }
    /// let model = Ruler { z: vec![1.02, 5.0], c: vec![1.0, 3.0] };
    /// let p = DMatrix::from_element(1, 1, 0.01);
    /// let compat = CompatibilityMatrix::compute(&model, &p, &ChiSquareGate::default()).unwrap();
    /// assert!(compat.is_compatible(0, 0) && !compat.is_compatible(0, 1));
    /// assert!(compat.candidates(1).is_empty());
    /// ```
    ///
    /// # Errors
    /// [`AssocError::DimensionMismatch`] if P is not n × n; the model's errors; a
    /// [`AssocError::Singular`] innovation covariance; non-finite values.
    pub fn compute<M: PairingModel + ?Sized>(
        model: &M,
        p: &DMatrix<f64>,
        gate: &ChiSquareGate,
    ) -> Result<Self> {
        let all: Vec<usize> = (0..model.num_observations()).collect();
        Self::compute_for(model, p, gate, &all)
    }

    /// As [`CompatibilityMatrix::compute`], testing only the observations listed (the
    /// others get no candidates) — e.g. those not yet paired in earlier unique-candidate
    /// rounds.
    ///
    /// # Errors
    /// As [`CompatibilityMatrix::compute`]; [`AssocError::InvalidPairing`] for an
    /// observation index out of range.
    pub fn compute_for<M: PairingModel + ?Sized>(
        model: &M,
        p: &DMatrix<f64>,
        gate: &ChiSquareGate,
        observations: &[usize],
    ) -> Result<Self> {
        Self::check_sizes(model, p, observations)?;
        let kept = model.pre_gate_all(observations, p, gate);
        Self::test_pairs(model, p, gate, observations, &kept)
    }

    /// The full test of the listed pairs only: `features[k]` lists the features to test
    /// for observation `observations[k]`, without any pre-gate. Use it to re-test, after
    /// re-linearising ([`crate::Relinearized`]), the pairs that survived the pre-gate at
    /// the prior estimate (the innovations agree to first order).
    ///
    /// # Errors
    /// As [`CompatibilityMatrix::compute_for`]; [`AssocError::DimensionMismatch`] if the
    /// two lists differ in length; [`AssocError::InvalidPairing`] for a feature out of range.
    pub fn compute_pairs<M: PairingModel + ?Sized>(
        model: &M,
        p: &DMatrix<f64>,
        gate: &ChiSquareGate,
        observations: &[usize],
        features: &[Vec<usize>],
    ) -> Result<Self> {
        Self::check_sizes(model, p, observations)?;
        if features.len() != observations.len() {
            return Err(AssocError::DimensionMismatch {
                what: "feature lists",
                expected: observations.len(),
                found: features.len(),
            });
        }
        let nf = model.num_features();
        for (&i, fs) in observations.iter().zip(features) {
            if let Some(&j) = fs.iter().find(|&&j| j >= nf) {
                return Err(AssocError::InvalidPairing {
                    observation: i,
                    feature: j,
                    reason: "feature index out of range",
                });
            }
        }
        Self::test_pairs(model, p, gate, observations, features)
    }

    fn check_sizes<M: PairingModel + ?Sized>(
        model: &M,
        p: &DMatrix<f64>,
        observations: &[usize],
    ) -> Result<()> {
        let n = model.state_dim();
        if p.nrows() != n || p.ncols() != n {
            return Err(AssocError::DimensionMismatch {
                what: "state covariance",
                expected: n,
                found: if p.nrows() != n { p.nrows() } else { p.ncols() },
            });
        }
        if let Some(&i) = observations
            .iter()
            .find(|&&i| i >= model.num_observations())
        {
            return Err(AssocError::InvalidPairing {
                observation: i,
                feature: 0,
                reason: "observation index out of range",
            });
        }
        Ok(())
    }

    fn test_pairs<M: PairingModel + ?Sized>(
        model: &M,
        p: &DMatrix<f64>,
        gate: &ChiSquareGate,
        observations: &[usize],
        kept: &[Vec<usize>],
    ) -> Result<Self> {
        let (no, nf) = (model.num_observations(), model.num_features());
        let mut out = Self {
            candidates: vec![Vec::new(); no],
            num_features: nf,
            state_dim: model.state_dim(),
            pre_gated: 0,
            tested: 0,
            impossible: 0,
            alpha: gate.alpha(),
        };
        for (&i, feats) in observations.iter().zip(kept) {
            out.pre_gated += nf.saturating_sub(feats.len());
            let mut list: Vec<Candidate> = Vec::new();
            for &j in feats {
                if j >= nf || list.iter().any(|c| c.feature == j) {
                    continue;
                }
                let Some(lin) = model.linearize(i, j)? else {
                    out.impossible += 1;
                    continue;
                };
                out.tested += 1;
                let (d2, s) = mahalanobis(&lin, p, i, j)?;
                if gate.accepts(d2, lin.dim()) {
                    list.push(Candidate {
                        feature: j,
                        d2,
                        lin,
                        s,
                    });
                }
            }
            list.sort_by(|a, b| a.d2.total_cmp(&b.d2));
            out.candidates[i] = list;
        }
        Ok(out)
    }

    /// Checks the invariants the strategies rely on (the fields are public): feature
    /// indices in range, no feature twice per observation, `S` of size m × m.
    ///
    /// # Errors
    /// [`AssocError::InvalidPairing`] naming the offending entry.
    pub fn validate(&self) -> Result<()> {
        for (i, cs) in self.candidates.iter().enumerate() {
            for (k, c) in cs.iter().enumerate() {
                let bad = |reason| AssocError::InvalidPairing {
                    observation: i,
                    feature: c.feature,
                    reason,
                };
                if c.feature >= self.num_features {
                    return Err(bad("feature index out of range"));
                }
                if cs[..k].iter().any(|o| o.feature == c.feature) {
                    return Err(bad("feature listed twice"));
                }
                let m = c.lin.dim();
                if m == 0 || c.s.nrows() != m || c.s.ncols() != m {
                    return Err(bad("innovation covariance of the wrong size"));
                }
                if c.lin
                    .h
                    .iter()
                    .any(|b| b.offset + b.width() > self.state_dim || b.block.nrows() != m)
                {
                    return Err(bad("Jacobian block outside the state"));
                }
            }
        }
        Ok(())
    }

    /// Number of observations.
    pub fn num_observations(&self) -> usize {
        self.candidates.len()
    }

    /// The compatible features of observation i by increasing `D²` (empty if i is out of
    /// range).
    pub fn candidates(&self, i: usize) -> &[Candidate] {
        self.candidates.get(i).map_or(&[], |v| v.as_slice())
    }

    /// The candidate entry of pairing (i, j), if compatible.
    pub fn candidate(&self, i: usize, j: usize) -> Option<&Candidate> {
        self.candidates(i).iter().find(|c| c.feature == j)
    }

    /// `D²_ij` if observation i is compatible with feature j.
    pub fn d2(&self, i: usize, j: usize) -> Option<f64> {
        self.candidate(i, j).map(|c| c.d2)
    }

    /// Whether observation i is individually compatible with feature j.
    pub fn is_compatible(&self, i: usize, j: usize) -> bool {
        self.candidate(i, j).is_some()
    }

    /// The stacked innovation `f_ℋ`, its covariance `S_ℋ` and the candidates of a set of
    /// individually compatible pairings.
    fn joint_system(
        &self,
        p: &DMatrix<f64>,
        pairs: &[(usize, usize)],
    ) -> Result<(DVector<f64>, DMatrix<f64>, Vec<&Candidate>)> {
        self.validate()?;
        if p.nrows() != self.state_dim || p.ncols() != self.state_dim {
            return Err(AssocError::DimensionMismatch {
                what: "state covariance",
                expected: self.state_dim,
                found: p.nrows(),
            });
        }
        let mut cands = Vec::with_capacity(pairs.len());
        for (k, &(i, j)) in pairs.iter().enumerate() {
            if pairs[..k].iter().any(|&(a, b)| a == i || b == j) {
                return Err(AssocError::InvalidPairing {
                    observation: i,
                    feature: j,
                    reason: "observation or feature repeated in the hypothesis",
                });
            }
            let c = self.candidate(i, j).ok_or(AssocError::InvalidPairing {
                observation: i,
                feature: j,
                reason: "not individually compatible",
            })?;
            cands.push(c);
        }
        let dim: usize = cands.iter().map(|c| c.lin.dim()).sum();
        let mut f = DVector::zeros(dim);
        let mut s = DMatrix::zeros(dim, dim);
        let mut oa = 0;
        for (ka, a) in cands.iter().enumerate() {
            let ma = a.lin.dim();
            f.rows_mut(oa, ma).copy_from(&a.lin.f);
            s.view_mut((oa, oa), (ma, ma)).copy_from(&a.s);
            let mut ob = oa + ma;
            let mut x = Vec::new();
            for b in cands.iter().skip(ka + 1) {
                let mb = b.lin.dim();
                x.clear();
                x.resize(ma * mb, 0.0);
                cross_into(a, b, p, &mut x, mb);
                for r in 0..ma {
                    for q in 0..mb {
                        s[(oa + r, ob + q)] = x[r * mb + q];
                        s[(ob + q, oa + r)] = x[r * mb + q];
                    }
                }
                ob += mb;
            }
            oa += ma;
        }
        Ok((f, s, cands))
    }

    /// The joint Mahalanobis distance `D²_ℋ` and dimension of a set of individually
    /// compatible pairings (see the module docs), with the stored linearisations.
    ///
    /// # Errors
    /// [`AssocError::InvalidPairing`] if a pairing is not in the matrix or a feature or
    /// observation repeats; [`AssocError::Singular`] if `S_ℋ` is not positive definite;
    /// [`AssocError::DimensionMismatch`] if P is not the matrix's state size.
    pub fn joint_d2(&self, p: &DMatrix<f64>, pairs: &[(usize, usize)]) -> Result<(f64, usize)> {
        let (f, s, _) = self.joint_system(p, pairs)?;
        if f.is_empty() {
            return Ok((0.0, 0));
        }
        let (i0, j0) = pairs[0];
        let chol = Cholesky::new(s).ok_or(AssocError::Singular {
            observation: i0,
            feature: j0,
        })?;
        Ok((f.dot(&chol.solve(&f)), f.len()))
    }

    /// The Kalman correction of the state mean that the pairings imply,
    /// `δ = −P H_ℋᵀ S_ℋ⁻¹ f_ℋ` (n-vector, in the state's perturbation coordinates): the
    /// linearisation point for [`crate::Relinearized`], or the update an EKF would apply.
    /// Costs `O(n · dim ℋ · w)`; P is not changed.
    ///
    /// # Errors
    /// As [`CompatibilityMatrix::joint_d2`].
    pub fn state_correction(
        &self,
        p: &DMatrix<f64>,
        pairs: &[(usize, usize)],
    ) -> Result<DVector<f64>> {
        let (f, s, cands) = self.joint_system(p, pairs)?;
        let n = self.state_dim;
        if f.is_empty() {
            return Ok(DVector::zeros(n));
        }
        let (i0, j0) = pairs[0];
        let chol = Cholesky::new(s).ok_or(AssocError::Singular {
            observation: i0,
            feature: j0,
        })?;
        let u = chol.solve(&f);
        // δ = −Σ_pairings Σ_blocks P[:, block] H_bᵀ u_pairing.
        let mut delta = DVector::zeros(n);
        let mut o = 0;
        for c in cands {
            let m = c.lin.dim();
            let uc = u.rows(o, m);
            for b in &c.lin.h {
                let v = b.block.transpose() * uc; // width
                delta -= p.columns(b.offset, b.width()) * v;
            }
            o += m;
        }
        Ok(delta)
    }
}

/// `out += H_a P H_bᵀ` (row-major `m_a × m_b`, row length `mb`), without allocating.
pub(crate) fn cross_into(
    a: &Candidate,
    b: &Candidate,
    p: &DMatrix<f64>,
    out: &mut [f64],
    mb: usize,
) {
    let ma = a.lin.dim();
    for ba in &a.lin.h {
        let ha = ba.block.as_slice(); // column-major ma × wa
        let wa = ba.width();
        for bb in &b.lin.h {
            let hb = bb.block.as_slice(); // column-major mb × wb
            let wb = bb.width();
            for r in 0..ma {
                for l in 0..wb {
                    let mut t = 0.0;
                    for k in 0..wa {
                        t += ha[r + k * ma] * p[(ba.offset + k, bb.offset + l)];
                    }
                    if t != 0.0 {
                        for q in 0..mb {
                            out[r * mb + q] += t * hb[q + l * mb];
                        }
                    }
                }
            }
        }
    }
}
