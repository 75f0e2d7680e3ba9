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
//! **Conditional candidate state.** Every open candidate c keeps `W_c`, `S_c|ℋ` and
//! `y_c = f_c − W_cᵀz_ℋ` for the current hypothesis; adding a pairing a appends `m_a` rows
//! to each `W_c` (`O(m_a · dim ℋ · m_c)`), and `D²_{ℋ∪c} = D²_ℋ + y_cᵀ S_c|ℋ⁻¹ y_c` follows
//! from an `m_c × m_c` factorisation. A candidate whose `D²_{ℋ∪c}` exceeds
//! `χ²_{dim ℋ + R, α}` (R: the largest dimension the open observations can still add) can
//! pair in no descendant — D² never decreases down a branch and that threshold never
//! increases — so it is dead for the whole subtree; the bound counts only observations
//! with a live candidate. Everything is restored from an undo log on backtracking, and
//! the search allocates nothing once its buffers have grown.
//!
//! Children are visited by increasing `D²_{ℋ∪c}` and, with [`ObservationOrder::Dynamic`],
//! the branching observation is the one with the fewest jointly compatible candidates, so
//! the first leaves reached are good hypotheses and a search stopped by its node or time
//! budget returns a useful best-so-far (and says so in [`JcbbResult::termination`]).
//!
//! Every accepted node is jointly compatible at its own dimension, as in Neira & Tardós;
//! which partial hypotheses are tested depends on the order of the levels, so different
//! orders can end with different (each jointly compatible) optima.

use std::time::{Duration, Instant};

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use crate::compat::cross_into;
use crate::{AssocError, Candidate, ChiSquareGate, CompatibilityMatrix, Hypothesis, Result};

/// In which order the observations become levels of the interpretation tree.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum ObservationOrder {
    /// By observation index.
    Given,
    /// Fewest individually compatible features first (ties by index), fixed for the
    /// whole search.
    FewestCandidatesFirst,
    /// At each node, the open observation with the fewest candidates still jointly
    /// compatible with the node's hypothesis (a dynamic "most constrained first" order:
    /// unambiguous pairings pin the robot early and the conditional gates of the rest
    /// shrink).
    #[default]
    Dynamic,
}

/// Budget and options of the search.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct JcbbOptions {
    /// Maximum number of interpretation-tree nodes (pairings pushed and `*` branches);
    /// `None` for no limit. Default 5 000: at most ≈ 40 ms for 20 × 50 and ≈ 50 ms for
    /// 30 × 200 on the development machine, where complete searches need a median of
    /// 20–110 nodes; in the benchmark scenes a larger budget did not pair better (see
    /// docs/performance.md).
    pub max_nodes: Option<u64>,
    /// Wall-clock budget; `None` for no limit (default).
    pub max_time: Option<Duration>,
    /// Level order.
    pub order: ObservationOrder,
}

impl Default for JcbbOptions {
    fn default() -> Self {
        Self {
            max_nodes: Some(5_000),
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
    compat.validate()?;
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

/// The search state. Besides the Cholesky factor of the current hypothesis, every
/// candidate c of the levels still open keeps its *conditional* quantities given the
/// current hypothesis ℋ — `W_c = L_ℋ⁻¹ S_ℋc`, `S_c|ℋ = S_c − W_cᵀW_c`,
/// `y_c = f_c − W_cᵀ z_ℋ` and `D²_{ℋ∪c}` — updated by `O(m_a · dim ℋ · m_c)` when a
/// pairing a is added and restored from an undo log on backtracking.
struct Search<'a> {
    p: &'a DMatrix<f64>,
    cands: Vec<&'a Candidate>,
    cand_obs: Vec<usize>,
    levels: Vec<Vec<usize>>,
    level_maxm: Vec<usize>,
    static_order: Option<Vec<usize>>,
    thr: Vec<f64>,
    stride: usize,
    l: Vec<f64>,
    z: Vec<f64>,
    // Per-candidate conditional state (flat, with offsets).
    m_of: Vec<usize>,
    w_off: Vec<usize>,
    s_off: Vec<usize>,
    y_off: Vec<usize>,
    w: Vec<f64>,
    s: Vec<f64>,
    y: Vec<f64>,
    d2c: Vec<f64>,
    dead: Vec<bool>,
    level_done: Vec<bool>,
    feat_used: Vec<bool>,
    /// Σ of the largest constraint dimension of the open levels.
    rem_dim: usize,
    /// (candidate, its first row in L).
    path: Vec<(usize, usize)>,
    d2_stack: Vec<f64>,
    dim: usize,
    d2: f64,
    // Undo log: (candidate, start in `undo_vals`), values, killed candidates, and the
    // log positions at each pushed pairing.
    undo_idx: Vec<(usize, usize)>,
    undo_vals: Vec<f64>,
    kill_log: Vec<usize>,
    marks: Vec<(usize, usize, usize)>,
    children: Vec<Vec<(f64, usize)>>,
    tmp: Vec<f64>,
    zbuf: Vec<f64>,
    cross: Vec<f64>,
    best: Vec<usize>,
    best_d2: f64,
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
        let mut levels: Vec<Vec<usize>> = Vec::new();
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
            levels.push(idx);
        }
        let static_order = match options.order {
            ObservationOrder::Given => Some((0..levels.len()).collect()),
            ObservationOrder::FewestCandidatesFirst => {
                let mut o: Vec<usize> = (0..levels.len()).collect();
                o.sort_by_key(|&k| (levels[k].len(), k));
                Some(o)
            }
            ObservationOrder::Dynamic => None,
        };
        let m_of: Vec<usize> = cands.iter().map(|c| c.lin.dim()).collect();
        let level_maxm: Vec<usize> = levels
            .iter()
            .map(|l| l.iter().map(|&c| m_of[c]).max().unwrap_or(0))
            .collect();
        let stride: usize = level_maxm.iter().sum();
        let thr = (0..=stride).map(|d| gate.threshold(d)).collect();
        let (mut w_off, mut s_off, mut y_off) = (Vec::new(), Vec::new(), Vec::new());
        let (mut s, mut y) = (Vec::new(), Vec::new());
        let mut nw = 0;
        for (c, cand) in cands.iter().enumerate() {
            let m = m_of[c];
            w_off.push(nw);
            nw += stride * m;
            s_off.push(s.len());
            for r in 0..m {
                for q in 0..m {
                    s.push(cand.s[(r, q)]);
                }
            }
            y_off.push(y.len());
            y.extend(cand.lin.f.iter().copied());
        }
        let d2c = cands.iter().map(|c| c.d2).collect();
        let nl = levels.len();
        let nc = cands.len();
        Self {
            p,
            cand_obs,
            m_of,
            w_off,
            s_off,
            y_off,
            w: vec![0.0; nw],
            s,
            y,
            d2c,
            dead: vec![false; nc],
            level_done: vec![false; nl],
            feat_used: vec![false; compat.num_features],
            rem_dim: stride,
            levels,
            level_maxm,
            static_order,
            thr,
            stride,
            l: vec![0.0; stride * stride],
            z: vec![0.0; stride],
            path: Vec::new(),
            d2_stack: Vec::new(),
            dim: 0,
            d2: 0.0,
            undo_idx: Vec::new(),
            undo_vals: Vec::new(),
            kill_log: Vec::new(),
            marks: Vec::new(),
            children: (0..=nl).map(|_| Vec::new()).collect(),
            tmp: Vec::new(),
            zbuf: Vec::new(),
            cross: Vec::new(),
            cands,
            best: Vec::new(),
            best_d2: 0.0,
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
        if self.nodes.is_multiple_of(64) && self.deadline.is_some_and(|d| Instant::now() >= d) {
            self.stopped = Some(Termination::TimeBudget);
            return false;
        }
        true
    }

    fn available(&self, c: usize) -> bool {
        !self.dead[c] && !self.feat_used[self.cands[c].feature]
    }

    fn viable(&self, c: usize) -> bool {
        self.available(c) && self.d2c[c] <= self.thr[self.dim + self.m_of[c]]
    }

    fn visit(&mut self, depth: usize) {
        if self.stopped.is_some() {
            return;
        }
        let paired = self.path.len();
        // Scan the open levels: how many can still be paired (bound), and which to branch on.
        let mut bound_levels = 0;
        let mut any_viable = false;
        let mut chosen: Option<(usize, usize)> = None; // (viable count, level)
        for k in 0..self.levels.len() {
            if self.level_done[k] {
                continue;
            }
            let (mut alive, mut viable) = (false, 0usize);
            for &c in &self.levels[k] {
                if self.available(c) {
                    alive = true;
                    if self.viable(c) {
                        viable += 1;
                    }
                }
            }
            bound_levels += usize::from(alive);
            any_viable |= viable > 0;
            if self.static_order.is_none() && viable > 0 && chosen.is_none_or(|(v, _)| viable < v) {
                chosen = Some((viable, k));
            }
        }
        if !self.can_improve(paired + bound_levels, self.d2) {
            return;
        }
        if !any_viable {
            // Leaf: nothing more can be paired on this branch.
            if self.can_improve(paired, self.d2) {
                self.best.clear();
                self.best.extend(self.path.iter().map(|&(c, _)| c));
                self.best_d2 = self.d2;
            }
            return;
        }
        let k = match &self.static_order {
            Some(order) => match order.iter().copied().find(|&k| !self.level_done[k]) {
                Some(k) => k,
                None => return,
            },
            None => match chosen {
                Some((_, k)) => k,
                None => return,
            },
        };
        let k_alive = self.levels[k].iter().any(|&c| self.available(c));
        let bound_rest = bound_levels - usize::from(k_alive);
        let mut children = std::mem::take(&mut self.children[depth]);
        children.clear();
        for &c in &self.levels[k] {
            if self.viable(c) {
                children.push((self.d2c[c], c));
            }
        }
        children.sort_by(|a, b| a.0.total_cmp(&b.0));
        self.level_done[k] = true;
        self.rem_dim -= self.level_maxm[k];
        for &(d2_new, c) in &children {
            if self.stopped.is_some() || !self.can_improve(paired + 1 + bound_rest, d2_new) {
                break;
            }
            if !self.tick() {
                break;
            }
            if self.push(c) {
                self.visit(depth + 1);
                self.pop();
            }
        }
        self.children[depth] = children;
        if self.can_improve(paired + bound_rest, self.d2) && self.tick() {
            self.visit(depth + 1);
        }
        self.level_done[k] = false;
        self.rem_dim += self.level_maxm[k];
    }

    /// Adds candidate a to the hypothesis and updates the open candidates; false (and no
    /// change) if its conditional covariance is not positive definite.
    fn push(&mut self, a: usize) -> bool {
        let ma = self.m_of[a];
        let dim0 = self.dim;
        let st = self.stride;
        // L22 = chol(S_a|ℋ) into tmp.
        self.tmp.clear();
        let so = self.s_off[a];
        self.tmp.extend_from_slice(&self.s[so..so + ma * ma]);
        if !chol_in_place(&mut self.tmp, ma) {
            return false;
        }
        // New rows of L: [W_aᵀ, L22], and z_a = L22⁻¹ y_a.
        let wo = self.w_off[a];
        let yo = self.y_off[a];
        let mut inc = 0.0;
        for q in 0..ma {
            let row = (dim0 + q) * st;
            for r in 0..dim0 {
                self.l[row + r] = self.w[wo + r * ma + q];
            }
            for k in 0..=q {
                self.l[row + dim0 + k] = self.tmp[q * ma + k];
            }
            let mut v = self.y[yo + q];
            for k in 0..q {
                v -= self.tmp[q * ma + k] * self.z[dim0 + k];
            }
            let zq = v / self.tmp[q * ma + q];
            self.z[dim0 + q] = zq;
            inc += zq * zq;
        }
        self.marks.push((
            self.undo_idx.len(),
            self.undo_vals.len(),
            self.kill_log.len(),
        ));
        let feature = self.cands[a].feature;
        self.feat_used[feature] = true;
        self.path.push((a, dim0));
        self.d2_stack.push(self.d2);
        self.dim = dim0 + ma;
        self.d2 += inc;
        let t_look = self.thr[(self.dim + self.rem_dim).min(st)];
        // Update every available candidate of the open levels.
        for k in 0..self.levels.len() {
            if self.level_done[k] {
                continue;
            }
            for idx in 0..self.levels[k].len() {
                let c = self.levels[k][idx];
                if !self.available(c) {
                    continue;
                }
                self.update_candidate(a, c, dim0);
                if self.d2c[c] > t_look {
                    self.dead[c] = true;
                    self.kill_log.push(c);
                }
            }
        }
        true
    }

    /// Conditions candidate c on the pairing a just added (rows `dim0..dim0+m_a` of L).
    fn update_candidate(&mut self, a: usize, c: usize, dim0: usize) {
        let (ma, mc, st) = (self.m_of[a], self.m_of[c], self.stride);
        let (wo, so, yo) = (self.w_off[c], self.s_off[c], self.y_off[c]);
        // Log the old conditional state.
        self.undo_idx.push((c, self.undo_vals.len()));
        self.undo_vals.extend_from_slice(&self.s[so..so + mc * mc]);
        self.undo_vals.extend_from_slice(&self.y[yo..yo + mc]);
        self.undo_vals.push(self.d2c[c]);
        // S_ac (ma × mc).
        self.cross.clear();
        self.cross.resize(ma * mc, 0.0);
        cross_into(self.cands[a], self.cands[c], self.p, &mut self.cross, mc);
        // New rows of W_c: L22⁻¹ (S_ac − L21 W_c).
        for ra in 0..ma {
            let row = (dim0 + ra) * st;
            let lrow = &self.l[row..row + dim0 + ra + 1];
            for q in 0..mc {
                let mut v = self.cross[ra * mc + q];
                for (k, &lk) in lrow[..dim0 + ra].iter().enumerate() {
                    v -= lk * self.w[wo + k * mc + q];
                }
                self.w[wo + (dim0 + ra) * mc + q] = v / lrow[dim0 + ra];
            }
        }
        // S_c|ℋ −= WnewᵀWnew, y_c −= Wnewᵀ z_a.
        for q1 in 0..mc {
            for q2 in 0..mc {
                let mut v = 0.0;
                for ra in 0..ma {
                    v += self.w[wo + (dim0 + ra) * mc + q1] * self.w[wo + (dim0 + ra) * mc + q2];
                }
                self.s[so + q1 * mc + q2] -= v;
            }
            let mut v = 0.0;
            for ra in 0..ma {
                v += self.w[wo + (dim0 + ra) * mc + q1] * self.z[dim0 + ra];
            }
            self.y[yo + q1] -= v;
        }
        // D²_{ℋ∪c} = D²_ℋ + y_cᵀ S_c|ℋ⁻¹ y_c.
        self.tmp.clear();
        self.tmp.extend_from_slice(&self.s[so..so + mc * mc]);
        let q = if chol_in_place(&mut self.tmp, mc) {
            self.zbuf.clear();
            let mut acc = 0.0;
            for r in 0..mc {
                let mut v = self.y[yo + r];
                for k in 0..r {
                    v -= self.tmp[r * mc + k] * self.zbuf[k];
                }
                let zr = v / self.tmp[r * mc + r];
                self.zbuf.push(zr);
                acc += zr * zr;
            }
            acc
        } else {
            f64::INFINITY
        };
        self.d2c[c] = if q.is_finite() {
            self.d2 + q
        } else {
            f64::INFINITY
        };
    }

    fn pop(&mut self) {
        let Some((ui, _uv, kl)) = self.marks.pop() else {
            return;
        };
        while self.undo_idx.len() > ui {
            let Some((c, start)) = self.undo_idx.pop() else {
                break;
            };
            let mc = self.m_of[c];
            let (so, yo) = (self.s_off[c], self.y_off[c]);
            self.s[so..so + mc * mc].copy_from_slice(&self.undo_vals[start..start + mc * mc]);
            self.y[yo..yo + mc]
                .copy_from_slice(&self.undo_vals[start + mc * mc..start + mc * mc + mc]);
            self.d2c[c] = self.undo_vals[start + mc * mc + mc];
            self.undo_vals.truncate(start);
        }
        while self.kill_log.len() > kl {
            if let Some(c) = self.kill_log.pop() {
                self.dead[c] = false;
            }
        }
        if let Some((a, dim0)) = self.path.pop() {
            self.feat_used[self.cands[a].feature] = false;
            self.dim = dim0;
        }
        if let Some(d2) = self.d2_stack.pop() {
            self.d2 = d2;
        }
    }
}

/// In-place Cholesky of a row-major m × m SPD matrix (lower triangle); false if not PD.
fn chol_in_place(a: &mut [f64], m: usize) -> bool {
    for j in 0..m {
        let mut d = a[j * m + j];
        for k in 0..j {
            d -= a[j * m + k] * a[j * m + k];
        }
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        let d = d.sqrt();
        a[j * m + j] = d;
        for i in (j + 1)..m {
            let mut v = a[i * m + j];
            for k in 0..j {
                v -= a[i * m + k] * a[j * m + k];
            }
            a[i * m + j] = v / d;
        }
    }
    true
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::{Linearization, StateBlock, state_cross_covariance};
    use nalgebra::DVector;

    fn cand(blocks: Vec<StateBlock>, m: usize) -> Candidate {
        Candidate {
            feature: 0,
            d2: 0.0,
            lin: Linearization {
                f: DVector::zeros(m),
                h: blocks,
                g: DMatrix::zeros(m, 0),
                c_y: DMatrix::zeros(0, 0),
            },
            s: DMatrix::identity(m, m),
        }
    }

    #[test]
    fn cross_into_matches_dense_products() {
        let n = 9;
        let a = DMatrix::from_fn(n, n, |i, j| ((i * 7 + j * 3) % 5) as f64 - 2.0);
        let p = &a * a.transpose();
        let ca = cand(
            vec![
                StateBlock::new(0, DMatrix::from_fn(2, 3, |i, j| (i + 2 * j) as f64 - 1.5)),
                StateBlock::new(5, DMatrix::from_fn(2, 2, |i, j| (i * j) as f64 + 0.5)),
            ],
            2,
        );
        let cb = cand(
            vec![
                StateBlock::new(
                    0,
                    DMatrix::from_fn(3, 3, |i, j| (i as f64 - j as f64) * 0.7),
                ),
                StateBlock::new(3, DMatrix::from_fn(3, 2, |i, j| (i + j) as f64 * 0.3)),
            ],
            3,
        );
        let mut out = vec![0.0; 6];
        crate::compat::cross_into(&ca, &cb, &p, &mut out, 3);
        let dense = state_cross_covariance(&ca.lin, &cb.lin, &p);
        let full = ca.lin.dense_h(n) * &p * cb.lin.dense_h(n).transpose();
        for r in 0..2 {
            for q in 0..3 {
                assert!((out[r * 3 + q] - dense[(r, q)]).abs() < 1e-9);
                assert!((full[(r, q)] - dense[(r, q)]).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn small_cholesky() {
        let mut a = vec![4.0, 2.0, 2.0, 3.0];
        assert!(chol_in_place(&mut a, 2));
        assert!((a[0] - 2.0).abs() < 1e-15 && (a[2] - 1.0).abs() < 1e-15);
        assert!((a[3] - 2f64.sqrt()).abs() < 1e-15);
        let mut b = vec![1.0, 2.0, 2.0, 1.0];
        assert!(!chol_in_place(&mut b, 2));
    }
}
