//! Calibration targets in images: chessboard and the CPS square-grid pattern.
