//! The Tsai camera model (owned by the calibration part; see `calib`).
