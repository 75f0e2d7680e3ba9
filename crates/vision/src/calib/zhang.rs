//! Linear start of the multi-view planar calibration that does not depend on the given
//! image centre: Zhang's closed-form solution from the views' homographies (Z. Zhang, "A
//! flexible new technique for camera calibration", IEEE PAMI 22(11), 2000, §3.1), with the
//! two intrinsics Tsai's model fixes — zero skew and the known aspect ratio
//! `fu/fv = sx d'y / d'x` — imposed, which leaves `(fv, Cx, Cy)`: two views suffice.
//!
//! 1. Homography `H_v` of each view (target plane `(x, y)` → pixels) by the normalised DLT
//!    (Hartley & Zisserman 2004, alg. 4.2): both point sets centred and scaled to a mean
//!    distance √2, `H` the eigenvector of the smallest eigenvalue of `AᵀA`.
//! 2. With `B = K⁻ᵀK⁻¹` (image of the absolute conic; `B12 = 0`, `B11 = B22/α²`), every
//!    view gives `h1ᵀBh2 = 0` and `h1ᵀBh1 = h2ᵀBh2`, linear in `b = (B22, B13, B23, B33)`;
//!    `b` is the eigenvector of the smallest eigenvalue of `VᵀV`. Pixels are first centred
//!    on the points' centroid and scaled (the constraints are equivariant under that
//!    similarity), for conditioning.
//! 3. `Cx = −B13/B11`, `Cy = −B23/B22`, `λ = B33 − B13²/B11 − B23²/B22`, `fv² = λ/B22`,
//!    `f = fv d'y`.
//! 4. Per view `[r1 r2 t] = K⁻¹H / ‖K⁻¹h1‖` (sign so that `t_z > 0`), `r3 = r1 × r2`, R the
//!    nearest rotation (SVD). Distortion is ignored (κ1 = 0): the refinement estimates it.

use nalgebra::{Matrix3, Point2, Point3, SMatrix, SVector, SymmetricEigen, Vector3};

use super::CalibrationPoints;
use crate::camera::{Camera, SensorConstants};

/// Similarity normalising points to centroid 0 and mean distance √2: `(cx, cy, s)`,
/// p' = (p − c) s.
fn normaliser(points: impl Iterator<Item = (f64, f64)> + Clone) -> Option<(f64, f64, f64)> {
    let n = points.clone().count() as f64;
    if n < 1.0 {
        return None;
    }
    let (sx, sy) = points
        .clone()
        .fold((0.0, 0.0), |a, p| (a.0 + p.0, a.1 + p.1));
    let (cx, cy) = (sx / n, sy / n);
    let d = points.map(|p| (p.0 - cx).hypot(p.1 - cy)).sum::<f64>() / n;
    (d > 0.0 && d.is_finite()).then(|| (cx, cy, std::f64::consts::SQRT_2 / d))
}

fn similarity(c: (f64, f64, f64)) -> Matrix3<f64> {
    Matrix3::new(c.2, 0.0, -c.2 * c.0, 0.0, c.2, -c.2 * c.1, 0.0, 0.0, 1.0)
}

/// Homography target (x, y) → pixel, normalised DLT.
fn homography(world: &[Point3<f64>], image: &[Point2<f64>]) -> Option<Matrix3<f64>> {
    let nw = normaliser(world.iter().map(|p| (p.x, p.y)))?;
    let ni = normaliser(image.iter().map(|p| (p.x, p.y)))?;
    let mut ata = SMatrix::<f64, 9, 9>::zeros();
    for (w, q) in world.iter().zip(image) {
        let (x, y) = ((w.x - nw.0) * nw.2, (w.y - nw.1) * nw.2);
        let (u, v) = ((q.x - ni.0) * ni.2, (q.y - ni.1) * ni.2);
        let r1 =
            SVector::<f64, 9>::from_column_slice(&[x, y, 1.0, 0.0, 0.0, 0.0, -u * x, -u * y, -u]);
        let r2 =
            SVector::<f64, 9>::from_column_slice(&[0.0, 0.0, 0.0, x, y, 1.0, -v * x, -v * y, -v]);
        ata += r1 * r1.transpose() + r2 * r2.transpose();
    }
    let e = SymmetricEigen::new(ata);
    let k = e.eigenvalues.imin();
    let h = e.eigenvectors.column(k);
    let hn = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
    // H = T_i⁻¹ H' T_w
    let h = similarity(ni).try_inverse()? * hn * similarity(nw);
    h.iter().all(|v| v.is_finite()).then_some(h)
}

/// Zhang's start: one camera per view (shared intrinsics, κ1 = 0), `None` when the views
/// do not determine it (fewer than two, parallel planes, a non-positive fv²).
pub(crate) fn start(sensor: &SensorConstants, views: &[CalibrationPoints]) -> Option<Vec<Camera>> {
    if views.len() < 2 {
        return None;
    }
    let hs: Vec<Matrix3<f64>> = views
        .iter()
        .map(|v| homography(&v.world, &v.image))
        .collect::<Option<_>>()?;
    let all = views
        .iter()
        .flat_map(|v| v.image.iter().map(|p| (p.x, p.y)));
    let (c0x, c0y, s) = normaliser(all)?;
    let t = similarity((c0x, c0y, s));
    let alpha = sensor.sx * sensor.dpy() / sensor.dpx();
    let a2 = alpha * alpha;
    let mut vtv = SMatrix::<f64, 4, 4>::zeros();
    let vij = |h: &Matrix3<f64>, i: usize, j: usize| {
        let (a, b) = (h.column(i), h.column(j));
        SVector::<f64, 4>::new(
            a[0] * b[0] / a2 + a[1] * b[1],
            a[0] * b[2] + a[2] * b[0],
            a[1] * b[2] + a[2] * b[1],
            a[2] * b[2],
        )
    };
    for h in &hs {
        let mut hn = t * h;
        hn /= hn.norm();
        let v12 = vij(&hn, 0, 1);
        let vd = vij(&hn, 0, 0) - vij(&hn, 1, 1);
        vtv += v12 * v12.transpose() + vd * vd.transpose();
    }
    let e = SymmetricEigen::new(vtv);
    let b = e.eigenvectors.column(e.eigenvalues.imin()).into_owned();
    let (b22, b13, b23, b33) = (b[0], b[1], b[2], b[3]);
    let b11 = b22 / a2;
    if b22 == 0.0 {
        return None;
    }
    let cxn = -b13 / b11;
    let cyn = -b23 / b22;
    let lambda = b33 - b13 * b13 / b11 - b23 * b23 / b22;
    let fv2 = lambda / b22;
    if !(fv2.is_finite() && fv2 > 0.0) {
        return None;
    }
    let fv = fv2.sqrt() / s;
    let fu = alpha * fv;
    let cx = cxn / s + c0x;
    let cy = cyn / s + c0y;
    let k = Matrix3::new(fu, 0.0, cx, 0.0, fv, cy, 0.0, 0.0, 1.0);
    let kinv = k.try_inverse()?;
    let mut sensor = *sensor;
    sensor.cx = cx;
    sensor.cy = cy;
    let f = fv * sensor.dpy();
    let mut cameras = Vec::with_capacity(views.len());
    for (h, view) in hs.iter().zip(views) {
        let m = kinv * h;
        let scale = 2.0 / (m.column(0).norm() + m.column(1).norm());
        let mut r1: Vector3<f64> = m.column(0) * scale;
        let mut r2: Vector3<f64> = m.column(1) * scale;
        let mut tv: Vector3<f64> = m.column(2) * scale;
        if tv.z < 0.0 {
            r1 = -r1;
            r2 = -r2;
            tv = -tv;
        }
        let q = Matrix3::from_columns(&[r1, r2, r1.cross(&r2)]);
        let svd = q.svd(true, true);
        let r = svd.u? * svd.v_t?;
        if r.determinant() < 0.0 {
            return None;
        }
        let cam = Camera {
            sensor,
            f,
            kappa1: 0.0,
            r,
            t: tv,
        };
        if cam.validate().is_err() || view.world.iter().any(|p| cam.world_to_camera(p).z <= 0.0) {
            return None;
        }
        cameras.push(cam);
    }
    Some(cameras)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn recovers_a_pinhole_camera_from_three_views_without_the_centre() {
        let sensor = SensorConstants::new(640.0, 640.0, 0.006, 0.006, 330.0, 250.0, 1.0).unwrap();
        let board: Vec<Point3<f64>> = (0..6)
            .flat_map(|r| (0..9).map(move |c| Point3::new(25.0 * c as f64, 25.0 * r as f64, 0.0)))
            .collect();
        let poses = [
            ([0.5, 0.1, 0.05], [-100.0, -60.0, 420.0]),
            ([-0.45, 0.2, -0.1], [-90.0, -70.0, 450.0]),
            ([0.3, -0.5, 0.2], [-110.0, -50.0, 480.0]),
        ];
        let views: Vec<CalibrationPoints> = poses
            .iter()
            .map(|(rpy, t)| {
                let cam = Camera::from_rpy(sensor, 3.2, 0.0, *rpy, Vector3::from(*t)).unwrap();
                let image = board.iter().map(|p| cam.project(p).unwrap()).collect();
                CalibrationPoints::new(board.clone(), image).unwrap()
            })
            .collect();
        // a wildly wrong given centre: the start does not use it
        let mut given = sensor;
        given.cx = -5.0;
        given.cy = 10.0;
        let cams = start(&given, &views).unwrap();
        let c = &cams[0];
        assert!((c.f - 3.2).abs() < 1e-6, "f {}", c.f);
        assert!((c.sensor.cx - 330.0).abs() < 1e-4, "cx {}", c.sensor.cx);
        assert!((c.sensor.cy - 250.0).abs() < 1e-4, "cy {}", c.sensor.cy);
        assert!((c.t - Vector3::new(-100.0, -60.0, 420.0)).norm() < 1e-4);
        assert!(start(&given, &views[..1]).is_none());
    }
}
