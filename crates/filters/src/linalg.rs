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
/// P ← J (P − W Wᵀ) Jᵀ,   J = blockdiag(blocks) (identity elsewhere)
/// ```
///
/// `boundaries` are the state indices where entity blocks start (ascending, from 0), so that
/// column tiles never split a block. Each tile of about 32 columns is corrected on and below
/// the diagonal while it sits in cache, then mirrored to the upper triangle (contiguous
/// writes), so the result is exactly symmetric.
pub(crate) fn fused_correction(
    p: &mut DMatrix<f64>,
    w: &DMatrix<f64>,
    blocks: &[DiagBlock],
    boundaries: &[usize],
) {
    const TILE: usize = 64;
    const ROWS: usize = 128;
    let n = p.nrows();
    let m = w.ncols();
    let ws = w.as_slice();
    let ps = p.as_mut_slice();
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
        // 1. Rank-m correction of rows j0..n of the tile's columns, in row chunks so that
        //    the chunk of W is reused from L1 by every column of the tile.
        let mut r0 = j0;
        while r0 < n {
            let r1 = (r0 + ROWS).min(n);
            for c in j0..j1 {
                let col = &mut ps[c * n + r0..c * n + r1];
                rank_update_chunk(col, ws, n, m, c, r0, r1);
            }
            r0 = r1;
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
        // 4. Mirror the tile's lower part (diagonal tile included) to the upper triangle.
        for c in j0..j1 {
            for i in (c + 1)..j1 {
                ps[c + i * n] = ps[i + c * n];
            }
        }
        for i in j1..n {
            for c in j0..j1 {
                ps[c + i * n] = ps[i + c * n];
            }
        }
    }
}

/// `col[i − r0] −= Σ_k W[i, k] W[c, k]` for rows `r0..r1` (W column-major, n rows, m columns),
/// four columns of W at a time.
#[inline]
fn rank_update_chunk(
    col: &mut [f64],
    ws: &[f64],
    n: usize,
    m: usize,
    c: usize,
    r0: usize,
    r1: usize,
) {
    let mut k = 0;
    while k + 4 <= m {
        let (a0, a1, a2, a3) = (
            ws[c + k * n],
            ws[c + (k + 1) * n],
            ws[c + (k + 2) * n],
            ws[c + (k + 3) * n],
        );
        let w0 = &ws[k * n + r0..k * n + r1];
        let w1 = &ws[(k + 1) * n + r0..(k + 1) * n + r1];
        let w2 = &ws[(k + 2) * n + r0..(k + 2) * n + r1];
        let w3 = &ws[(k + 3) * n + r0..(k + 3) * n + r1];
        for ((((x, b0), b1), b2), b3) in col.iter_mut().zip(w0).zip(w1).zip(w2).zip(w3) {
            *x -= a0 * b0 + a1 * b1 + a2 * b2 + a3 * b3;
        }
        k += 4;
    }
    while k + 2 <= m {
        let (a0, a1) = (ws[c + k * n], ws[c + (k + 1) * n]);
        let w0 = &ws[k * n + r0..k * n + r1];
        let w1 = &ws[(k + 1) * n + r0..(k + 1) * n + r1];
        for ((x, b0), b1) in col.iter_mut().zip(w0).zip(w1) {
            *x -= a0 * b0 + a1 * b1;
        }
        k += 2;
    }
    if k < m {
        let a0 = ws[c + k * n];
        let w0 = &ws[k * n + r0..k * n + r1];
        for (x, b0) in col.iter_mut().zip(w0) {
            *x -= a0 * b0;
        }
    }
}
