//! cps-association (being written).
