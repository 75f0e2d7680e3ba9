//! Joint compatibility branch and bound (Neira & Tardós 2001, "Data association in
//! stochastic mapping using the joint compatibility test", IEEE T-RA 17(6)).
//!
//! The interpretation tree has one level per observation; at each level the observation
//! is paired with one of its individually compatible, still unused features, or left
//! unpaired (`*`). A node `ℋ` is kept only if it is *jointly* compatible,
//! `D²_ℋ ≤ χ²_{dim ℋ, α}` (§III), and the search maximises the number of pairings, ties
//! broken by the smallest `D²_ℋ`. Branch and bound (§IV): a branch is cut when even
//! pairing every remaining observation cannot beat the best hypothesis found (more
//! pairings, or as many with a smaller `D²`, which never decreases down a branch).
//!
//! **Incremental joint distance.** With `L_ℋ` the Cholesky factor of `S_ℋ` and
//! `z_ℋ = L_ℋ⁻¹ f_ℋ` (so `D²_ℋ = |z_ℋ|²`), adding a pairing c with innovation `f_c`,
//! covariance `S_c` and cross-covariance `S_ℋc = H_ℋ P H_cᵀ` costs one forward
//! substitution, `O(dim(ℋ)² m)`, instead of a new `O(dim³)` factorisation:
//!
//! ```text
//! W   = L_ℋ⁻¹ S_ℋc                      (dim ℋ × m)
//! L_c = chol(S_c − Wᵀ W)                 (m × m, Schur complement)
//! z_c = L_c⁻¹ (f_c − Wᵀ z_ℋ)
//! D²_{ℋ∪c} = D²_ℋ + |z_c|²,   L_{ℋ∪c} = [L_ℋ 0; Wᵀ L_c]
//! ```
//!
//! The candidates of a node are evaluated first and visited by increasing `D²_{ℋ∪c}`, so
//! the first leaves reached are good hypotheses and a search stopped by its node or time
//! budget returns a useful best-so-far (and says so in [`JcbbResult::termination`]).

use std::time::{Duration, Instant};

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use crate::{AssocError, Candidate, ChiSquareGate, CompatibilityMatrix, Hypothesis, Result};

/// In which order the observations become levels of the interpretation tree.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum ObservationOrder {
    /// By observation index.
    Given,
    /// Fewest individually compatible features first (ties by index): unambiguous
    /// pairings pin the robot early, which shrinks the conditional gates of the rest.
    #[default]
    FewestCandidatesFirst,
}

/// Budget and options of the search.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct JcbbOptions {
    /// Maximum number of interpretation-tree nodes (candidate evaluations and `*`
    /// branches); `None` for no limit. Default 200 000 (≈ 0.1–0.5 s).
    pub max_nodes: Option<u64>,
    /// Wall-clock budget; `None` for no limit (default).
    pub max_time: Option<Duration>,
    /// Level order.
    pub order: ObservationOrder,
}

impl Default for JcbbOptions {
    fn default() -> Self {
        Self {
            max_nodes: Some(200_000),
            max_time: None,
            order: ObservationOrder::default(),
        }
    }
}

/// Why the search ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Termination {
    /// The whole tree was explored (or cut by the bound): the hypothesis is optimal.
    Complete,
    /// [`JcbbOptions::max_nodes`] was reached: best hypothesis found so far.
    NodeBudget,
    /// [`JcbbOptions::max_time`] was reached: best hypothesis found so far.
    TimeBudget,
}

/// The outcome of [`jcbb`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JcbbResult {
    /// The best jointly compatible hypothesis found.
    pub hypothesis: Hypothesis,
    /// Interpretation-tree nodes visited.
    pub nodes: u64,
    /// Whether the search completed or ran out of budget.
    pub termination: Termination,
}

impl JcbbResult {
    /// True if the search explored the whole (bounded) tree.
    pub fn is_complete(&self) -> bool {
        self.termination == Termination::Complete
    }
}

/// Joint compatibility branch and bound over the individually compatible pairings of
/// `compat`, with the state covariance `p` they were computed with.
///
/// ```
/// # use cps_association::*;
/// # use nalgebra::{DMatrix, DVector};
/// /// Readings z_i = x + c_j + noise of a 1-D robot x against features c_j.
/// struct Ruler { z: Vec<f64>, c: Vec<f64> }
/// impl PairingModel for Ruler {
///     fn num_observations(&self) -> usize { self.z.len() }
///     fn num_features(&self) -> usize { self.c.len() }
///     fn state_dim(&self) -> usize { 1 }
///     fn linearize(&self, i: usize, j: usize) -> Result<Option<Linearization>> {
///         Ok(Some(Linearization { f: DVector::from_element(1, self.z[i] - self.c[j]),
///             h: vec![StateBlock::new(0, DMatrix::from_element(1, 1, -1.0))],
///             g: DMatrix::from_element(1, 1, 1.0), c_y: DMatrix::from_element(1, 1, 1e-4) }))
///     }
/// }
/// // The robot is 0.3 m further than believed (σ = 0.3 m): every reading is shifted.
/// let model = Ruler { z: vec![1.3, 2.3, 4.0], c: vec![1.0, 1.3, 2.0, 4.2] };
/// let p = DMatrix::from_element(1, 1, 0.09);
/// let gate = ChiSquareGate::default();
/// let compat = CompatibilityMatrix::compute(&model, &p, &gate).unwrap();
/// let nn = nearest_neighbour(&compat, &p, &gate).unwrap();
/// let jc = jcbb(&compat, &p, &gate, &JcbbOptions::default()).unwrap();
/// assert_eq!(nn.pairing, vec![Some(1), Some(2), Some(3)]); // fooled by the close features
/// assert!(!nn.jointly_compatible);
/// assert_eq!(jc.hypothesis.pairing, vec![Some(0), Some(2), None]); // one consistent shift
/// assert!(jc.is_complete());
/// ```
///
/// # Errors
/// [`AssocError::DimensionMismatch`] if P is not of the state's size.
pub fn jcbb(
    compat: &CompatibilityMatrix,
    p: &DMatrix<f64>,
    gate: &ChiSquareGate,
    options: &JcbbOptions,
) -> Result<JcbbResult> {
    let n = compat.state_dim;
    if p.nrows() != n || p.ncols() != n {
        return Err(AssocError::DimensionMismatch {
            what: "state covariance",
            expected: n,
            found: if p.nrows() != n { p.nrows() } else { p.ncols() },
        });
    }
    let mut search = Search::new(compat, p, gate, options);
    search.visit(0);
    let mut pairing = vec![None; compat.num_observations()];
    let mut dim = 0;
    for &c in &search.best {
        pairing[search.cand_obs[c]] = Some(search.cands[c].feature);
        dim += search.cands[c].lin.dim();
    }
    let hypothesis = Hypothesis {
        pairing,
        joint_d2: search.best_d2,
        dim,
        jointly_compatible: gate.accepts(search.best_d2, dim),
    };
    Ok(JcbbResult {
        hypothesis,
        nodes: search.nodes,
        termination: search.stopped.unwrap_or(Termination::Complete),
    })
}

/// Per-level scratch, kept across nodes so that the search does not allocate once warm.
#[derive(Default)]
struct LevelScratch {
    /// (D² after adding, candidate, start of its rows in `rows`).
    entries: Vec<(f64, usize, usize)>,
    /// For each evaluated candidate: its m new rows of L (each `dim + m` long), then `z_c`.
    rows: Vec<f64>,
    /// `S_ℋc`, then W in place (dim × m, row-major).
    cross: Vec<f64>,
    /// Schur complement / its factor (m × m) and the right-hand side (m).
    small: Vec<f64>,
    rhs: Vec<f64>,
}

struct Search<'a> {
    p: &'a DMatrix<f64>,
    cands: Vec<&'a Candidate>,
    cand_obs: Vec<usize>,
    levels: Vec<Vec<usize>>,
    thr: Vec<f64>,
    stride: usize,
    l: Vec<f64>,
    z: Vec<f64>,
    /// (candidate, its first row in L).
    path: Vec<(usize, usize)>,
    feat_used: Vec<bool>,
    dim: usize,
    d2: f64,
    best: Vec<usize>,
    best_d2: f64,
    scratch: Vec<LevelScratch>,
    nodes: u64,
    max_nodes: u64,
    deadline: Option<Instant>,
    stopped: Option<Termination>,
}

impl<'a> Search<'a> {
    fn new(
        compat: &'a CompatibilityMatrix,
        p: &'a DMatrix<f64>,
        gate: &ChiSquareGate,
        options: &JcbbOptions,
    ) -> Self {
        let mut cands = Vec::new();
        let mut cand_obs = Vec::new();
        let mut levels: Vec<(usize, Vec<usize>)> = Vec::new();
        for (i, cs) in compat.candidates.iter().enumerate() {
            if cs.is_empty() {
                continue;
            }
            let mut idx = Vec::with_capacity(cs.len());
            for c in cs {
                idx.push(cands.len());
                cands.push(c);
                cand_obs.push(i);
            }
            levels.push((i, idx));
        }
        if options.order == ObservationOrder::FewestCandidatesFirst {
            levels.sort_by_key(|(i, c)| (c.len(), *i));
        }
        let levels: Vec<Vec<usize>> = levels.into_iter().map(|(_, c)| c).collect();
        let stride: usize = levels
            .iter()
            .map(|l| l.iter().map(|&c| cands[c].lin.dim()).max().unwrap_or(0))
            .sum();
        let thr = (0..=stride).map(|d| gate.threshold(d)).collect();
        let scratch = (0..levels.len()).map(|_| LevelScratch::default()).collect();
        Self {
            p,
            cands,
            cand_obs,
            levels,
            thr,
            stride,
            l: vec![0.0; stride * stride],
            z: vec![0.0; stride],
            path: Vec::new(),
            feat_used: vec![false; compat.num_features],
            dim: 0,
            d2: 0.0,
            best: Vec::new(),
            best_d2: 0.0,
            scratch,
            nodes: 0,
            max_nodes: options.max_nodes.unwrap_or(u64::MAX),
            deadline: options.max_time.map(|t| Instant::now() + t),
            stopped: None,
        }
    }

    /// Whether a branch that can reach at most `max_paired` pairings with a joint D² of at
    /// least `d2` could beat the best hypothesis.
    fn can_improve(&self, max_paired: usize, d2: f64) -> bool {
        let best = self.best.len();
        max_paired > best || (max_paired == best && d2 < self.best_d2)
    }

    /// Counts a node; false when the budget is exhausted.
    fn tick(&mut self) -> bool {
        if self.stopped.is_some() {
            return false;
        }
        self.nodes += 1;
        if self.nodes > self.max_nodes {
            self.stopped = Some(Termination::NodeBudget);
            return false;
        }
        if self.nodes.is_multiple_of(128) && self.deadline.is_some_and(|d| Instant::now() >= d) {
            self.stopped = Some(Termination::TimeBudget);
            return false;
        }
        true
    }

    fn visit(&mut self, level: usize) {
        if self.stopped.is_some() {
            return;
        }
        if level == self.levels.len() {
            if self.can_improve(self.path.len(), self.d2) {
                self.best.clear();
                self.best.extend(self.path.iter().map(|&(c, _)| c));
                self.best_d2 = self.d2;
            }
            return;
        }
        let paired = self.path.len();
        let rem_after = self.levels.len() - level - 1;
        if self.can_improve(paired + 1 + rem_after, self.d2) {
            let mut sc = std::mem::take(&mut self.scratch[level]);
            sc.entries.clear();
            sc.rows.clear();
            for k in 0..self.levels[level].len() {
                let c = self.levels[level][k];
                if self.feat_used[self.cands[c].feature] {
                    continue;
                }
                if !self.tick() {
                    break;
                }
                let start = sc.rows.len();
                if let Some(d2) = self.evaluate(c, &mut sc) {
                    sc.entries.push((d2, c, start));
                } else {
                    sc.rows.truncate(start);
                }
            }
            sc.entries.sort_by(|a, b| a.0.total_cmp(&b.0));
            for e in 0..sc.entries.len() {
                let (d2_new, c, start) = sc.entries[e];
                if self.stopped.is_some() || !self.can_improve(paired + 1 + rem_after, d2_new) {
                    break;
                }
                let m = self.cands[c].lin.dim();
                let (dim0, d2_0) = (self.dim, self.d2);
                let w = dim0 + m;
                for q in 0..m {
                    let src = &sc.rows[start + q * w..start + (q + 1) * w];
                    let row = (dim0 + q) * self.stride;
                    self.l[row..row + w].copy_from_slice(src);
                }
                let zs = start + m * w;
                self.z[dim0..dim0 + m].copy_from_slice(&sc.rows[zs..zs + m]);
                self.path.push((c, dim0));
                self.feat_used[self.cands[c].feature] = true;
                self.dim = w;
                self.d2 = d2_new;
                self.visit(level + 1);
                self.path.pop();
                self.feat_used[self.cands[c].feature] = false;
                self.dim = dim0;
                self.d2 = d2_0;
            }
            self.scratch[level] = sc;
        }
        if self.can_improve(paired + rem_after, self.d2) && self.tick() {
            self.visit(level + 1);
        }
    }

    /// Joint D² of the current hypothesis plus candidate c, if jointly compatible; its new
    /// rows of L and z are appended to `sc.rows`.
    fn evaluate(&self, c: usize, sc: &mut LevelScratch) -> Option<f64> {
        let cand = self.cands[c];
        let m = cand.lin.dim();
        let dim = self.dim;
        let st = self.stride;
        // S_ℋc, row-major dim × m.
        sc.cross.clear();
        sc.cross.resize(dim * m, 0.0);
        for &(a, oa) in &self.path {
            let ma = self.cands[a].lin.dim();
            cross_into(
                self.cands[a],
                cand,
                self.p,
                &mut sc.cross[oa * m..(oa + ma) * m],
                m,
            );
        }
        // W = L⁻¹ S_ℋc (forward substitution, in place).
        for r in 0..dim {
            let lr = &self.l[r * st..r * st + r + 1];
            for q in 0..m {
                let mut v = sc.cross[r * m + q];
                for (k, &lrk) in lr[..r].iter().enumerate() {
                    v -= lrk * sc.cross[k * m + q];
                }
                sc.cross[r * m + q] = v / lr[r];
            }
        }
        // Schur complement S_c − WᵀW, factorised in place (lower, row-major).
        sc.small.clear();
        sc.small.resize(m * m, 0.0);
        for q1 in 0..m {
            for q2 in 0..=q1 {
                let mut v = cand.s[(q1, q2)];
                for r in 0..dim {
                    v -= sc.cross[r * m + q1] * sc.cross[r * m + q2];
                }
                sc.small[q1 * m + q2] = v;
            }
        }
        for j in 0..m {
            let mut d = sc.small[j * m + j];
            for k in 0..j {
                d -= sc.small[j * m + k] * sc.small[j * m + k];
            }
            if !(d > 0.0 && d.is_finite()) {
                return None;
            }
            let d = d.sqrt();
            sc.small[j * m + j] = d;
            for i in (j + 1)..m {
                let mut v = sc.small[i * m + j];
                for k in 0..j {
                    v -= sc.small[i * m + k] * sc.small[j * m + k];
                }
                sc.small[i * m + j] = v / d;
            }
        }
        // z_c = L_c⁻¹ (f_c − Wᵀ z_ℋ).
        sc.rhs.clear();
        let mut inc = 0.0;
        for q in 0..m {
            let mut v = cand.lin.f[q];
            for r in 0..dim {
                v -= sc.cross[r * m + q] * self.z[r];
            }
            for k in 0..q {
                v -= sc.small[q * m + k] * sc.rhs[k];
            }
            let zq = v / sc.small[q * m + q];
            inc += zq * zq;
            sc.rhs.push(zq);
        }
        let d2 = self.d2 + inc;
        if d2.is_nan() || d2 > self.thr[dim + m] {
            return None;
        }
        // New rows of L: [Wᵀ row q, L_c row q (lower part, zero-padded)], then `z_c`.
        for q in 0..m {
            for r in 0..dim {
                sc.rows.push(sc.cross[r * m + q]);
            }
            for k in 0..m {
                sc.rows.push(if k <= q { sc.small[q * m + k] } else { 0.0 });
            }
        }
        sc.rows.extend_from_slice(&sc.rhs);
        Some(d2)
    }
}

/// `out += H_a P H_bᵀ` (row-major `m_a × m_b`, row length `mb`), without allocating.
fn cross_into(a: &Candidate, b: &Candidate, p: &DMatrix<f64>, out: &mut [f64], mb: usize) {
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
