//! Small dense kernels shared by the filters.
//!
//! nalgebra provides the factorisations (Cholesky) and the matrix products (`gemm`, backed by
//! `matrixmultiply`); what is written here are the symmetric rank-m corrections of a large
//! covariance, which nalgebra has no `syrk` for, and a symmetrisation pass.

use nalgebra::DMatrix;

/// Replaces `m` by `(m + mᵀ)/2` (square matrices), walking the matrix in column-major
/// tiles so that the transpose reads stay in cache.
pub(crate) fn symmetrize(m: &mut DMatrix<f64>) {
    let n = m.nrows().min(m.ncols());
    const T: usize = 32;
    let mut jb = 0;
    while jb < n {
        let je = (jb + T).min(n);
        let mut ib = jb;
        while ib < n {
            let ie = (ib + T).min(n);
            for j in jb..je {
                let i0 = if ib == jb { j + 1 } else { ib };
                for i in i0..ie {
                    let v = 0.5 * (m[(i, j)] + m[(j, i)]);
                    m[(i, j)] = v;
                    m[(j, i)] = v;
                }
            }
            ib = ie;
        }
        jb = je;
    }
}

/// `P ← P − W Wᵀ` for an `n × n` symmetric `P` and an `n × m` `W`: the rank-m covariance
/// correction of the Kalman update in square-root form (`K S Kᵀ = W Wᵀ`, `W = P Hᵀ L⁻ᵀ`,
/// `S = L Lᵀ`). The result is symmetric up to round-off (symmetrise afterwards).
pub(crate) fn downdate(p: &mut DMatrix<f64>, w: &DMatrix<f64>) {
    let wt = w.transpose();
    p.gemm(-1.0, w, &wt, 1.0);
}

/// `P ← P − X Yᵀ` (general rank-m correction).
pub(crate) fn sub_outer(p: &mut DMatrix<f64>, x: &DMatrix<f64>, y: &DMatrix<f64>) {
    let yt = y.transpose();
    p.gemm(-1.0, x, &yt, 1.0);
}

/// True if every entry is finite.
pub(crate) fn all_finite(m: &DMatrix<f64>) -> bool {
    m.iter().all(|v| v.is_finite())
}

/// A diagonal block `J` (dof × dof, top-left of a 3 × 3) of a block-diagonal Jacobian,
/// starting at state index `off`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct DiagBlock {
    pub off: usize,
    pub dof: usize,
    pub j: nalgebra::Matrix3<f64>,
}

/// The fused SPmap covariance correction, in one pass over the lower triangle:
///
/// ```text
/// P ← J (P − W Wᵀ) Jᵀ,   J = diag(d) · blockdiag(blocks) (identity elsewhere)
/// ```
///
/// The diagonal `d` (length n, or `None` for all ones) carries the blocks whose Jacobian is
/// diagonal (edges: the dy row scaled by cos dφ); `blocks` the others (the robot's rotation),
/// which must not overlap the entries of `d` that differ from 1.
///
/// Only the lower triangle of `p` is read and written (it is the authoritative half; the
/// upper triangle outside the diagonal tiles is left stale — see [`mirror_lower`]).
/// `boundaries` are the state indices where entity blocks start (ascending, from 0), so that
/// column tiles never split a block. Each tile of about 64 columns is corrected on and below
/// the diagonal while it sits in cache.
pub(crate) fn fused_correction(
    p: &mut DMatrix<f64>,
    w: &DMatrix<f64>,
    diag: Option<&[f64]>,
    blocks: &[DiagBlock],
    boundaries: &[usize],
) {
    const TILE: usize = 64;
    let n = p.nrows();
    let m = w.ncols();
    let wt = w.transpose();
    // Tiles at block boundaries.
    let mut cuts = Vec::with_capacity(n / TILE + 2);
    cuts.push(0);
    for &b in boundaries.iter().chain(std::iter::once(&n)) {
        let last = cuts.last().copied().unwrap_or(0);
        if (b >= last + TILE || b == n) && b > last {
            cuts.push(b);
        }
    }
    let mut cols: Vec<f64> = Vec::with_capacity(3 * n);
    let mut first_block = 0; // first J block at or after the tile start
    for t in cuts.windows(2) {
        let (j0, j1) = (t[0], t[1]);
        while first_block < blocks.len() && blocks[first_block].off < j0 {
            first_block += 1;
        }
        let tile_blocks = &blocks[first_block..];
        // 1. Rank-m correction of rows j0..n of the tile's columns (matrixmultiply's packed
        //    gemm on the tile: rows below the tile are never read or written twice).
        if m > 0 {
            let mut tile = p.view_mut((j0, j0), (n - j0, j1 - j0));
            tile.gemm(-1.0, &w.rows(j0, n - j0), &wt.columns(j0, j1 - j0), 1.0);
        }
        let ps = p.as_mut_slice();
        // The diagonal tile in full (the blocks on the diagonal mix both halves).
        for c in j0..j1 {
            for i in (c + 1)..j1 {
                ps[c + i * n] = ps[i + c * n];
            }
        }
        // 2a. The diagonal part of J: P[i, c] ← d_i d_c P[i, c] (vectorised, one sweep).
        if let Some(d) = diag {
            for c in j0..j1 {
                let dc = d[c];
                let col = &mut ps[c * n + j0..(c + 1) * n];
                for (x, di) in col.iter_mut().zip(&d[j0..n]) {
                    *x *= di * dc;
                }
            }
        }
        // 2. Rows: P[rows_a, c] ← J_a P[rows_a, c] for the blocks at or below the tile.
        if !tile_blocks.is_empty() {
            for c in j0..j1 {
                let col = &mut ps[c * n..(c + 1) * n];
                for b in tile_blocks {
                    let y = &mut col[b.off..b.off + b.dof];
                    let mut out = [0.0; 3];
                    for (a, o) in out.iter_mut().enumerate().take(b.dof) {
                        for (bb, v) in y.iter().enumerate() {
                            *o += b.j[(a, bb)] * v;
                        }
                    }
                    y.copy_from_slice(&out[..b.dof]);
                }
            }
        }
        // 3. Columns: P[j0.., cols_b] ← P[j0.., cols_b] J_bᵀ for the blocks inside the tile.
        for b in tile_blocks.iter().take_while(|b| b.off < j1) {
            let len = n - j0;
            cols.clear();
            for bb in 0..b.dof {
                cols.extend_from_slice(&ps[(b.off + bb) * n + j0..(b.off + bb + 1) * n]);
            }
            for a in 0..b.dof {
                let out = &mut ps[(b.off + a) * n + j0..(b.off + a + 1) * n];
                out.fill(0.0);
                for bb in 0..b.dof {
                    let wgt = b.j[(a, bb)];
                    if wgt != 0.0 {
                        for (o, s) in out.iter_mut().zip(&cols[bb * len..(bb + 1) * len]) {
                            *o += wgt * s;
                        }
                    }
                }
            }
        }
    }
}

/// Copies the lower triangle of a square matrix onto its upper triangle, in tiles (the
/// writes are contiguous runs of a tile's height).
pub(crate) fn mirror_lower(p: &mut DMatrix<f64>) {
    const T: usize = 64;
    let n = p.nrows();
    let ps = p.as_mut_slice();
    let mut j0 = 0;
    while j0 < n {
        let j1 = (j0 + T).min(n);
        for i in j0..n {
            for c in j0..j1.min(i) {
                ps[c + i * n] = ps[i + c * n];
            }
        }
        j0 = j1;
    }
}
