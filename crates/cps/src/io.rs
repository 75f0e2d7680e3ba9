//! Output files written atomically: a temporary file in the same directory, then a rename,
//! so that an interrupted run never leaves a half-written report.

use std::io::Write;
use std::path::{Path, PathBuf};

use cps_spmodel::Location;
use serde::Serialize;

/// Errors of the output layer.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// Creating, writing or renaming a file failed.
    #[error("cannot write {path}: {source}")]
    Io {
        /// The file being written.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// Serialising a value to JSON failed.
    #[error("cannot serialise {path}: {source}")]
    Json {
        /// The file being written.
        path: PathBuf,
        /// The underlying error.
        source: serde_json::Error,
    },
    /// Rendering a figure failed.
    #[error("cannot draw {path}: {message}")]
    Plot {
        /// The figure being written.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}

/// Writes `bytes` to `path` atomically (temporary file in the same directory, fsync, rename).
///
/// # Errors
/// [`OutputError::Io`] naming the file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), OutputError> {
    let io = |source| OutputError::Io {
        path: path.to_path_buf(),
        source,
    };
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&dir).map_err(io)?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into());
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.map_err(io)
}

/// Serialises `value` as pretty JSON and writes it atomically.
///
/// # Errors
/// [`OutputError::Json`] or [`OutputError::Io`].
pub fn write_json<T: Serialize + ?Sized>(path: &Path, value: &T) -> Result<(), OutputError> {
    let mut s = serde_json::to_string_pretty(value).map_err(|source| OutputError::Json {
        path: path.to_path_buf(),
        source,
    })?;
    s.push('\n');
    write_atomic(path, s.as_bytes())
}

/// Formats a trajectory in the TUM format (`time x y z qx qy qz qw`, one pose a line), the
/// format the usual evaluation tools (evo, the TUM RGB-D scripts) read. The planar location
/// (x, y, φ) becomes z = 0 and the quaternion of a rotation by φ about z.
pub fn tum_string(poses: &[(f64, Location)]) -> String {
    let mut s = String::with_capacity(poses.len() * 80);
    s.push_str("# timestamp tx ty tz qx qy qz qw\n");
    for (t, l) in poses {
        let (sz, cz) = (0.5 * l.phi).sin_cos();
        s.push_str(&format!(
            "{t:.6} {:.6} {:.6} 0 0 0 {sz:.9} {cz:.9}\n",
            l.x, l.y
        ));
    }
    s
}

/// Writes a trajectory in the TUM format, atomically.
///
/// # Errors
/// [`OutputError::Io`].
pub fn write_tum(path: &Path, poses: &[(f64, Location)]) -> Result<(), OutputError> {
    write_atomic(path, tum_string(poses).as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atomic_write_replaces_whole_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("sub/report.json");
        write_json(&p, &vec![1, 2, 3]).unwrap();
        write_json(&p, &vec![4]).unwrap();
        let s = std::fs::read_to_string(&p).unwrap();
        assert_eq!(s.trim(), "[\n  4\n]");
        // no temporary files left behind
        let n = std::fs::read_dir(p.parent().unwrap()).unwrap().count();
        assert_eq!(n, 1);
    }

    #[test]
    fn tum_quaternion_encodes_heading() {
        let s = tum_string(&[(1.0, Location::new(1.0, 2.0, std::f64::consts::FRAC_PI_2))]);
        let line = s.lines().nth(1).unwrap();
        let v: Vec<f64> = line.split(' ').map(|x| x.parse().unwrap()).collect();
        assert_eq!(v.len(), 8);
        assert!((v[6] - (0.5f64).sqrt()).abs() < 1e-9 && (v[7] - (0.5f64).sqrt()).abs() < 1e-9);
    }
}
