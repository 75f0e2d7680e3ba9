//! cps-dataset (being written).
