//! cps-sim (being written).
