#![doc = include_str!("../README.md")]

pub mod carmen;
mod error;
pub mod icp;
pub mod scan;
pub mod segmentation;

pub use error::{LaserError, Result};
pub use icp::{IcpOptions, IcpResult, ReferenceScan, ScanMatcher};
pub use scan::{BeamAngles, NoiseModel, Scan, ScanPoint};
pub use segmentation::{
    FeatureKind, LineSegment, PointFeature, ScanFeatures, SegmentationOptions, Segmenter,
    orient_segment_towards, reverse_segment, segment_scans,
};
pub mod synthetic;
