//! cps-filters (being written).
