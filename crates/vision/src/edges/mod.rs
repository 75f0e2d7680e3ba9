//! Vertical edges from images as uncertain projection rays.
