//! Tsai calibration: coplanar, non-coplanar, full optimisation, multi-view.
