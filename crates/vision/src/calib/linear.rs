//! Tsai's closed-form stages: the radial alignment constraint (RAC) solved as a linear
//! least-squares problem, Ty and its sign, R, sx (non-coplanar), then the linear estimate
//! of f and Tz that ignores distortion (Tsai 1987, §III-B/§III-C, stages 1 and 2, steps
//! i–iii). The arithmetic follows Willson's v3.0b3 `cal_main.c` step by step so that the
//! basic methods agree with his to the last printed digit (see `docs/calibration.md`).

use nalgebra::{DMatrix, DVector, Matrix3, Point2, Point3};

use crate::camera::{SensorConstants, rotation_from_rpy, rpy_from_rotation};
use crate::{Result, VisionError};

/// Condition-number limit of the column-scaled linear systems: above it the system is
/// reported as degenerate (collinear points, coplanar data in the non-coplanar method,
/// a plane seen head-on, …).
const MAX_CONDITION: f64 = 1e12;

/// Smallest sine of the target plane's tilt against the image plane (0.5°) below which
/// coplanar calibration is reported as degenerate.
pub(crate) const MIN_TILT: f64 = 0.0087;

/// Sine of the tilt (5°) below which a multi-view start takes f and Tz from the other
/// views.
pub(crate) const HEAD_ON_TILT: f64 = 0.087;

/// The result of the linear stages: everything but the refinement of f, Tz, κ1.
#[derive(Debug, Clone)]
pub(crate) struct LinearEstimate {
    /// Rotation as Willson keeps it after the linear stage (coplanar: rows 1, 2 from the
    /// RAC, not exactly orthogonal; non-coplanar: rebuilt from its RPY angles).
    pub r: Matrix3<f64>,
    /// Tx, Ty \[mm\].
    pub tx: f64,
    /// Ty \[mm\].
    pub ty: f64,
    /// Linear estimate of f \[mm\].
    pub f: f64,
    /// Linear estimate of Tz \[mm\].
    pub tz: f64,
    /// sx (estimated for non-coplanar data, the sensor's value otherwise).
    pub sx: f64,
    /// Multi-view mode only: the plane is seen nearly head-on, f and Tz not estimated.
    pub head_on: bool,
    /// Distorted sensor coordinates of the points with the final sx \[mm\].
    pub xd: Vec<f64>,
    /// Same, y \[mm\].
    pub yd: Vec<f64>,
}

/// Least squares `M a = b`: conditioning judged by an SVD of the column-scaled `M`, the
/// solution computed as Willson does (see [`normal_equations`]).
fn solve_ls(m: DMatrix<f64>, b: DVector<f64>, what: &str) -> Result<DVector<f64>> {
    let mut scaled = m.clone();
    for j in 0..scaled.ncols() {
        let n = scaled.column(j).norm();
        if !(n.is_finite() && n > 0.0) {
            return Err(VisionError::DegenerateCalibration {
                reason: format!("{what}: column {j} of the linear system is zero"),
            });
        }
        scaled.column_mut(j).scale_mut(1.0 / n);
    }
    let sv = scaled.singular_values();
    let (smax, smin) = (sv.max(), sv.min());
    if smin.is_nan() || smin <= 0.0 || smax / smin > MAX_CONDITION {
        return Err(VisionError::DegenerateCalibration {
            reason: format!(
                "{what}: the linear system is rank deficient (condition {:.3e})",
                smax / smin
            ),
        });
    }
    // the solution itself as Willson computes it: normal equations MᵀM a = Mᵀb, MᵀM
    // inverted by Gauss–Jordan with full pivoting (his `solve_system`, `matinvert`,
    // `matmul`), so that the digits agree; the SVD above only judges the conditioning
    normal_equations(&m, &b).ok_or_else(|| VisionError::DegenerateCalibration {
        reason: format!("{what}: singular normal equations"),
    })
}

/// Least squares through the normal equations with Willson's arithmetic (summation order,
/// Gauss–Jordan inversion with full pivoting, a = ((MᵀM)⁻¹ Mᵀ) b).
// index loops kept: the order of every operation is the point (bit-compatible results)
#[allow(clippy::needless_range_loop)]
fn normal_equations(m: &DMatrix<f64>, b: &DVector<f64>) -> Option<DVector<f64>> {
    let (rows, n) = m.shape();
    // MtM[i][j] = Σ_k M[k][i] M[k][j]
    let mut a = vec![vec![0.0; n]; n];
    for i in 0..n {
        for j in 0..n {
            let mut t = 0.0;
            for k in 0..rows {
                t += m[(k, i)] * m[(k, j)];
            }
            a[i][j] = t;
        }
    }
    // matinvert
    let mut l = vec![0usize; n];
    let mut mm = vec![0usize; n];
    for k in 0..n {
        l[k] = k;
        mm[k] = k;
        let mut biga = a[k][k];
        for (i, row) in a.iter().enumerate().skip(k) {
            for (j, v) in row.iter().enumerate().skip(k) {
                if v.abs() > biga.abs() {
                    biga = *v;
                    l[k] = i;
                    mm[k] = j;
                }
            }
        }
        let i = l[k];
        if i > k {
            for j in 0..n {
                let hold = -a[k][j];
                a[k][j] = a[i][j];
                a[i][j] = hold;
            }
        }
        let j = mm[k];
        if j > k {
            for row in a.iter_mut() {
                let hold = -row[k];
                row[k] = row[j];
                row[j] = hold;
            }
        }
        if biga == 0.0 {
            return None;
        }
        for (i, row) in a.iter_mut().enumerate() {
            if i != k {
                row[k] /= -biga;
            }
        }
        for i in 0..n {
            if i != k {
                let hold = a[i][k];
                for j in 0..n {
                    if j != k {
                        let akj = a[k][j];
                        a[i][j] += hold * akj;
                    }
                }
            }
        }
        for j in 0..n {
            if j != k {
                a[k][j] /= biga;
            }
        }
        a[k][k] = 1.0 / biga;
    }
    for k in (0..n.saturating_sub(1)).rev() {
        let i = l[k];
        if i > k {
            for row in a.iter_mut() {
                let hold = row[k];
                row[k] = -row[i];
                row[i] = hold;
            }
        }
        let j = mm[k];
        if j > k {
            for c in 0..n {
                let hold = a[k][c];
                a[k][c] = -a[j][c];
                a[j][c] = hold;
            }
        }
    }
    // Mdag[i][r] = Σ_k inv[i][k] M[r][k]; x[i] = Σ_r Mdag[i][r] b[r]
    let mut x = DVector::zeros(n);
    let mut mdag = vec![0.0; rows];
    for i in 0..n {
        for (r, md) in mdag.iter_mut().enumerate() {
            let mut t = 0.0;
            for k in 0..n {
                t += a[i][k] * m[(r, k)];
            }
            *md = t;
        }
        let mut t = 0.0;
        for r in 0..rows {
            t += mdag[r] * b[r];
        }
        x[i] = t;
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

fn distorted_sensor(
    sensor: &SensorConstants,
    sx: f64,
    image: &[Point2<f64>],
) -> (Vec<f64>, Vec<f64>) {
    let dpx = sensor.dpx();
    let dpy = sensor.dpy();
    image
        .iter()
        .map(|p| (dpx * (p.x - sensor.cx) / sx, dpy * (p.y - sensor.cy)))
        .unzip()
}

/// Index of the point farthest from the image centre (Willson: first maximum of r²).
fn far_point(xd: &[f64], yd: &[f64]) -> usize {
    let mut far = 0;
    let mut best = 0.0;
    for (i, (x, y)) in xd.iter().zip(yd).enumerate() {
        let d = x * x + y * y;
        if d > best {
            best = d;
            far = i;
        }
    }
    far
}

fn check_ty(ty: f64, tz: f64) -> Result<()> {
    if !ty.is_finite() || ty.abs() < 1e-4 * tz.abs() {
        return Err(VisionError::DegenerateCalibration {
            reason: format!(
                "Ty = {ty:.3e} mm is (nearly) zero: the world origin lies on the camera's \
                 y_c = 0 plane; move the world origin away from the image centre and the \
                 camera's Y axis"
            ),
        });
    }
    Ok(())
}

/// Linear estimate of f and Tz from the y equations with κ1 = 0 (Tsai 1987, §III-B
/// stage 2 step i): `[y_c' −Yd] (f, Tz)ᵀ = w_c Yd`, `y_c' = r4 x + r5 y + r6 z + Ty`,
/// `w_c = r7 x + r8 y + r9 z`.
fn approximate_f_tz(
    r: &Matrix3<f64>,
    ty: f64,
    world: &[Point3<f64>],
    yd: &[f64],
) -> Result<(f64, f64)> {
    let n = world.len();
    let mut m = DMatrix::zeros(n, 2);
    let mut b = DVector::zeros(n);
    for (i, p) in world.iter().enumerate() {
        m[(i, 0)] = r[(1, 0)] * p.x + r[(1, 1)] * p.y + r[(1, 2)] * p.z + ty;
        m[(i, 1)] = -yd[i];
        b[i] = (r[(2, 0)] * p.x + r[(2, 1)] * p.y + r[(2, 2)] * p.z) * yd[i];
    }
    let a = solve_ls(
        m,
        b,
        "linear f and Tz (is the plane seen head-on, parallel to the image plane?)",
    )?;
    Ok((a[0], a[1]))
}

/// The other solution of the coplanar rotation (r3, r6, r7, r8 negated) with its linear
/// f and Tz, when that f is positive (Tsai's sign test can pick the wrong one when the
/// fixed image centre is off and the plane tilt is large).
pub(crate) fn coplanar_alternative(
    est: &LinearEstimate,
    world: &[Point3<f64>],
) -> Option<LinearEstimate> {
    let mut r = est.r;
    r[(0, 2)] = -r[(0, 2)];
    r[(1, 2)] = -r[(1, 2)];
    r[(2, 0)] = -r[(2, 0)];
    r[(2, 1)] = -r[(2, 1)];
    let (f, tz) = approximate_f_tz(&r, est.ty, world, &est.yd).ok()?;
    (f > 0.0 && tz > 0.0).then(|| LinearEstimate {
        r,
        f,
        tz,
        ..est.clone()
    })
}

/// The mirrored rotation solution of a coplanar estimate (r3, r6, r7, r8 negated) with
/// f, Tz of the same magnitudes: the start of a second full optimisation when Tsai's sign
/// test is unreliable (strong distortion or weak perspective make the linear f, Tz poor).
pub(crate) fn coplanar_mirrored(est: &LinearEstimate) -> LinearEstimate {
    let mut r = est.r;
    r[(0, 2)] = -r[(0, 2)];
    r[(1, 2)] = -r[(1, 2)];
    r[(2, 0)] = -r[(2, 0)];
    r[(2, 1)] = -r[(2, 1)];
    LinearEstimate {
        r,
        f: est.f.abs(),
        tz: est.tz.abs(),
        ..est.clone()
    }
}

/// Coplanar linear stages (Willson's `cc_compute_*`): the world points must have z = 0.
pub(crate) fn coplanar(
    min_tilt: f64,
    sensor: &SensorConstants,
    world: &[Point3<f64>],
    image: &[Point2<f64>],
) -> Result<LinearEstimate> {
    let n = world.len();
    let (xd, yd) = distorted_sensor(sensor, sensor.sx, image);
    // RAC: [Yd x, Yd y, Yd, −Xd x, −Xd y] U = Xd, U = (r1, r2, Tx, r4, r5)/Ty
    let mut m = DMatrix::zeros(n, 5);
    let mut b = DVector::zeros(n);
    for (i, p) in world.iter().enumerate() {
        m[(i, 0)] = yd[i] * p.x;
        m[(i, 1)] = yd[i] * p.y;
        m[(i, 2)] = yd[i];
        m[(i, 3)] = -xd[i] * p.x;
        m[(i, 4)] = -xd[i] * p.y;
        b[i] = xd[i];
    }
    let u = solve_ls(
        m,
        b,
        "radial alignment constraint (collinear points, or origin at the image centre?)",
    )?;
    let (r1p, r2p, r4p, r5p) = (u[0], u[1], u[3], u[4]);
    // Ty² (Tsai 1987, eq. (13)–(14); Willson's special cases when a pair vanishes)
    const EPS: f64 = 1e-8;
    let ty2 = if r1p.abs() < EPS && r2p.abs() < EPS {
        1.0 / (r4p * r4p + r5p * r5p)
    } else if r4p.abs() < EPS && r5p.abs() < EPS {
        1.0 / (r1p * r1p + r2p * r2p)
    } else if r1p.abs() < EPS && r4p.abs() < EPS {
        1.0 / (r2p * r2p + r5p * r5p)
    } else if r2p.abs() < EPS && r5p.abs() < EPS {
        1.0 / (r1p * r1p + r4p * r4p)
    } else {
        let sr = r1p * r1p + r2p * r2p + r4p * r4p + r5p * r5p;
        let det = r1p * r5p - r4p * r2p;
        (sr - (sr * sr - 4.0 * det * det).sqrt()) / (2.0 * det * det)
    };
    if !(ty2.is_finite() && ty2 > 0.0) {
        return Err(VisionError::DegenerateCalibration {
            reason: format!("Ty² = {ty2:e} from the radial alignment constraint"),
        });
    }
    // sign of Ty from the point farthest from the centre (§III-B stage 1 step ii)
    let far = far_point(&xd, &yd);
    let mut ty = ty2.sqrt();
    {
        let x = u[0] * ty * world[far].x + u[1] * ty * world[far].y + u[2] * ty;
        let y = u[3] * ty * world[far].x + u[4] * ty * world[far].y + ty;
        if x.is_sign_negative() != xd[far].is_sign_negative()
            || y.is_sign_negative() != yd[far].is_sign_negative()
        {
            ty = -ty;
        }
    }
    let tx = u[2] * ty;
    // R (step iii): rows 1 and 2 completed to unit length, row 3 their cross product
    let r1 = u[0] * ty;
    let r2 = u[1] * ty;
    let r3 = (1.0 - r1 * r1 - r2 * r2).sqrt();
    let r4 = u[3] * ty;
    let r5 = u[4] * ty;
    let mut r6 = (1.0 - r4 * r4 - r5 * r5).sqrt();
    if !(r1 * r4 + r2 * r5).is_sign_negative() {
        r6 = -r6;
    }
    if !(r3.is_finite() && r6.is_finite()) {
        return Err(VisionError::DegenerateCalibration {
            reason: "rotation rows from the radial alignment constraint exceed unit length".into(),
        });
    }
    let mut r = Matrix3::new(
        r1,
        r2,
        r3,
        r4,
        r5,
        r6,
        r2 * r6 - r3 * r5,
        r3 * r4 - r1 * r6,
        r1 * r5 - r2 * r4,
    );
    // multi-view mode (min_tilt = 0): a view seen nearly head-on gets no f, Tz of its own
    // (they are not separable); the caller supplies them from the other views
    if min_tilt == 0.0 && r[(2, 0)].hypot(r[(2, 1)]) < HEAD_ON_TILT {
        return Ok(LinearEstimate {
            r,
            tx,
            ty,
            f: 0.0,
            tz: 0.0,
            sx: sensor.sx,
            xd,
            yd,
            head_on: true,
        });
    }
    let (mut f, mut tz) = approximate_f_tz(&r, ty, world, &yd)?;
    if f < 0.0 {
        // the other solution of the orthonormal matrix (§III-B stage 1 step iii)
        r[(0, 2)] = -r[(0, 2)];
        r[(1, 2)] = -r[(1, 2)];
        r[(2, 0)] = -r[(2, 0)];
        r[(2, 1)] = -r[(2, 1)];
        (f, tz) = approximate_f_tz(&r, ty, world, &yd)?;
        if f < 0.0 {
            return Err(VisionError::DegenerateCalibration {
                reason: "f < 0 for both rotation solutions: possible handedness problem with \
                         the data (left-handed world frame?)"
                    .into(),
            });
        }
    }
    check_ty(ty, tz)?;
    // a plane seen (nearly) head-on: r7, r8 vanish and f, Tz are not separable
    let tilt = r[(2, 0)].hypot(r[(2, 1)]);
    if tilt < min_tilt {
        return Err(VisionError::DegenerateCalibration {
            reason: format!(
                "the target plane is seen head-on (tilt {:.3}°): f and Tz cannot be separated; \
                 tilt the plane (Tsai recommends ≥ 30°)",
                tilt.asin().to_degrees()
            ),
        });
    }
    Ok(LinearEstimate {
        r,
        tx,
        ty,
        f,
        tz,
        sx: sensor.sx,
        xd,
        yd,
        head_on: false,
    })
}

/// Non-coplanar linear stages (Willson's `ncc_compute_*`, with the orthonormal
/// `ncc_compute_better_R`): estimates sx too.
pub(crate) fn noncoplanar(
    sensor: &SensorConstants,
    world: &[Point3<f64>],
    image: &[Point2<f64>],
) -> Result<LinearEstimate> {
    let n = world.len();
    let (xd, yd) = distorted_sensor(sensor, sensor.sx, image);
    // RAC: U = (sx r1, sx r2, sx r3, sx Tx, r4, r5, r6)/Ty (Tsai 1987, §III-C stage 1)
    let mut m = DMatrix::zeros(n, 7);
    let mut b = DVector::zeros(n);
    for (i, p) in world.iter().enumerate() {
        m[(i, 0)] = yd[i] * p.x;
        m[(i, 1)] = yd[i] * p.y;
        m[(i, 2)] = yd[i] * p.z;
        m[(i, 3)] = yd[i];
        m[(i, 4)] = -xd[i] * p.x;
        m[(i, 5)] = -xd[i] * p.y;
        m[(i, 6)] = -xd[i] * p.z;
        b[i] = xd[i];
    }
    let u = solve_ls(
        m,
        b,
        "radial alignment constraint (coplanar or collinear data given to the non-coplanar \
         method?)",
    )?;
    let ty2 = 1.0 / (u[4] * u[4] + u[5] * u[5] + u[6] * u[6]);
    if !(ty2.is_finite() && ty2 > 0.0) {
        return Err(VisionError::DegenerateCalibration {
            reason: format!("Ty² = {ty2:e} from the radial alignment constraint"),
        });
    }
    let far = far_point(&xd, &yd);
    let p = world[far];
    let mut ty = ty2.sqrt();
    {
        let x = (u[0] * p.x + u[1] * p.y + u[2] * p.z + u[3]) * ty;
        let y = (u[4] * p.x + u[5] * p.y + u[6] * p.z) * ty + ty;
        if x.is_sign_negative() != xd[far].is_sign_negative()
            || y.is_sign_negative() != yd[far].is_sign_negative()
        {
            ty = -ty;
        }
    }
    // Willson keeps Tx = U4 Ty (Tsai: U4 Ty / sx); `willson_tx` reproduces him.
    let tx = u[3] * ty;
    let sx = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt() * ty.abs();
    if !(sx.is_finite() && sx > 0.0) {
        return Err(VisionError::DegenerateCalibration {
            reason: format!("sx = {sx:e} from the radial alignment constraint"),
        });
    }
    let (xd, yd) = distorted_sensor(sensor, sx, image);
    let r1 = u[0] * ty / sx;
    let r2 = u[1] * ty / sx;
    let r3 = u[2] * ty / sx;
    let r4 = u[4] * ty;
    let r5 = u[5] * ty;
    let r6 = u[6] * ty;
    let r7 = r2 * r6 - r3 * r5;
    // "better R": through the RPY angles of the estimate, hence orthonormal
    let rz = r4.atan2(r1);
    let (sg, cg) = rz.sin_cos();
    let ry = (-r7).atan2(r1 * cg + r4 * sg);
    let rx = (r3 * sg - r6 * cg).atan2(r5 * cg - r2 * sg);
    let mut r = rotation_from_rpy(rx, ry, rz);
    let (mut f, mut tz) = approximate_f_tz(&r, ty, world, &yd)?;
    if f < 0.0 {
        r[(0, 2)] = -r[(0, 2)];
        r[(1, 2)] = -r[(1, 2)];
        r[(2, 0)] = -r[(2, 0)];
        r[(2, 1)] = -r[(2, 1)];
        // Willson re-solves the angles but keeps this matrix for the next steps
        let _ = rpy_from_rotation(&r);
        (f, tz) = approximate_f_tz(&r, ty, world, &yd)?;
        if f < 0.0 {
            return Err(VisionError::DegenerateCalibration {
                reason: "f < 0 for both rotation solutions: possible handedness problem with \
                         the data (left-handed world frame?)"
                    .into(),
            });
        }
    }
    check_ty(ty, tz)?;
    Ok(LinearEstimate {
        r,
        tx,
        ty,
        f,
        tz,
        sx,
        xd,
        yd,
        head_on: false,
    })
}
