//! R. Willson's text formats (v3.0b3): calibration data (`load_cd_data`: one point per
//! line, `xw yw zw Xf Yf` in mm, mm, mm, pix, pix) and the camera-model dump
//! (`dump_cp_cc_data`: 19 numbers, one per line — Ncx, Nfx, dx, dy, dpx, dpy, Cx, Cy, sx,
//! f, κ1, Tx, Ty, Tz, Rx, Ry, Rz \[rad\], p1, p2 — optionally after a title line).

use std::path::Path;

use nalgebra::{Point2, Point3, Vector3};

use super::CalibrationPoints;
use crate::camera::{Camera, SensorConstants};
use crate::{Result, VisionError};

fn parse_err(file: &str, line: usize, message: impl Into<String>) -> VisionError {
    VisionError::CalibrationParse {
        file: file.to_string(),
        line,
        message: message.into(),
    }
}

/// Parses calibration data in Willson's format: whitespace-separated `xw yw zw Xf Yf` per
/// line; blank lines and lines starting with `#` are skipped. `file` names the source in
/// errors.
///
/// # Errors
/// [`VisionError::CalibrationParse`] with the line number for a line without exactly five
/// numbers or with a non-finite value; an empty file is an error too.
pub fn parse_willson_points(text: &str, file: &str) -> Result<CalibrationPoints> {
    let mut world = Vec::new();
    let mut image = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let t = line.trim();
        if t.is_empty() || t.starts_with('#') {
            continue;
        }
        let mut v = [0.0; 5];
        let mut n = 0;
        for tok in t.split_whitespace() {
            if n == 5 {
                return Err(parse_err(file, i + 1, "more than 5 numbers"));
            }
            v[n] = tok
                .parse::<f64>()
                .map_err(|e| parse_err(file, i + 1, format!("`{tok}`: {e}")))?;
            if !v[n].is_finite() {
                return Err(parse_err(file, i + 1, format!("non-finite value `{tok}`")));
            }
            n += 1;
        }
        if n != 5 {
            return Err(parse_err(
                file,
                i + 1,
                format!("{n} numbers, expected 5 (xw yw zw Xf Yf)"),
            ));
        }
        world.push(Point3::new(v[0], v[1], v[2]));
        image.push(Point2::new(v[3], v[4]));
    }
    if world.is_empty() {
        return Err(parse_err(file, 0, "no calibration points"));
    }
    CalibrationPoints::new(world, image)
}

/// Reads a Willson calibration-data file (see [`parse_willson_points`]).
///
/// # Errors
/// [`VisionError::CalibrationIo`], or as [`parse_willson_points`].
pub fn read_willson_points(path: impl AsRef<Path>) -> Result<CalibrationPoints> {
    let path = path.as_ref();
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| VisionError::CalibrationIo {
        file: name.clone(),
        source,
    })?;
    parse_willson_points(&text, &name)
}

/// Parses Willson's camera-model dump (19 numbers; a leading non-numeric title line and
/// blank lines are skipped). The dump's dpx, dpy must agree with dx Ncx / Nfx and dy.
///
/// # Errors
/// [`VisionError::CalibrationParse`] (wrong count, bad number, inconsistent dpx/dpy),
/// or the camera's validation error.
pub fn parse_willson_camera(text: &str, file: &str) -> Result<Camera> {
    let mut v = Vec::with_capacity(19);
    let mut last_line = 0;
    for (i, line) in text.lines().enumerate() {
        let t = line.trim();
        if t.is_empty() {
            continue;
        }
        last_line = i + 1;
        let toks: Vec<&str> = t.split_whitespace().collect();
        let nums: std::result::Result<Vec<f64>, _> =
            toks.iter().map(|s| s.parse::<f64>()).collect();
        match nums {
            Ok(ns) => v.extend(ns),
            Err(e) if v.is_empty() && !t.starts_with(|c: char| c.is_ascii_digit() || c == '-') => {
                // a title line before the numbers
                let _ = e;
            }
            Err(e) => return Err(parse_err(file, i + 1, format!("`{t}`: {e}"))),
        }
    }
    if v.len() != 19 {
        return Err(parse_err(
            file,
            last_line,
            format!("{} numbers, expected 19 (Ncx … p2)", v.len()),
        ));
    }
    let sensor = SensorConstants::new(v[0], v[1], v[2], v[3], v[6], v[7], v[8])?;
    let rel = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b.abs().max(1e-12);
    if !rel(v[4], sensor.dpx()) || !rel(v[5], sensor.dpy()) {
        return Err(parse_err(
            file,
            last_line,
            format!(
                "dpx, dpy = {}, {} disagree with dx Ncx/Nfx, dy = {}, {}",
                v[4],
                v[5],
                sensor.dpx(),
                sensor.dpy()
            ),
        ));
    }
    Camera::from_rpy(
        sensor,
        v[9],
        v[10],
        [v[14], v[15], v[16]],
        Vector3::new(v[11], v[12], v[13]),
    )
}

/// Reads a Willson camera-model dump (see [`parse_willson_camera`]).
///
/// # Errors
/// [`VisionError::CalibrationIo`], or as [`parse_willson_camera`].
pub fn read_willson_camera(path: impl AsRef<Path>) -> Result<Camera> {
    let path = path.as_ref();
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| VisionError::CalibrationIo {
        file: name.clone(),
        source,
    })?;
    parse_willson_camera(&text, &name)
}

/// Formats a camera as Willson's dump (`%17.10le`-like, one number per line; p1 = p2 = 0).
pub fn format_willson_camera(camera: &Camera) -> String {
    let s = &camera.sensor;
    let rpy = camera.rpy();
    let vals = [
        s.ncx,
        s.nfx,
        s.dx,
        s.dy,
        s.dpx(),
        s.dpy(),
        s.cx,
        s.cy,
        s.sx,
        camera.f,
        camera.kappa1,
        camera.t.x,
        camera.t.y,
        camera.t.z,
        rpy[0],
        rpy[1],
        rpy[2],
        0.0,
        0.0,
    ];
    let mut out = String::new();
    for v in vals {
        out.push_str(&format!("{v:17.10e}\n"));
    }
    out
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn parse_errors_carry_the_line() {
        let e = parse_willson_points("1 2 0 3 4\n1 2 0 3\n", "x.dat").unwrap_err();
        assert!(matches!(e, VisionError::CalibrationParse { line: 2, .. }));
        let e = parse_willson_points("1 2 0 3 nan\n", "x.dat").unwrap_err();
        assert!(matches!(e, VisionError::CalibrationParse { line: 1, .. }));
        let e = parse_willson_points("1 2 0 3 x\n", "x.dat").unwrap_err();
        assert!(matches!(e, VisionError::CalibrationParse { line: 1, .. }));
        assert!(parse_willson_points("\n\n", "x.dat").is_err());
        let p = parse_willson_points("# c\n 1.0e+01 2 0 3 4\n\n5 6 0 7 8\n", "x").unwrap();
        assert_eq!(p.len(), 2);
        assert!(parse_willson_camera("1\n2\n", "c").is_err());
    }

    #[test]
    fn camera_round_trip() {
        let cam = Camera::from_rpy(
            SensorConstants::photometrics_star_i(),
            70.0,
            -6e-4,
            [0.5, 0.01, 0.03],
            Vector3::new(-100.0, -85.0, 2000.0),
        )
        .unwrap();
        let text = format!("Title line\n{}", format_willson_camera(&cam));
        let back = parse_willson_camera(&text, "t").unwrap();
        assert!((back.f - cam.f).abs() < 1e-8);
        assert!((back.r - cam.r).norm() < 1e-9);
    }
}
