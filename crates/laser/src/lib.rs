//! cps-laser (being written).
