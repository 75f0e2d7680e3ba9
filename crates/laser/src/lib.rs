#![doc = include_str!("../README.md")]

pub mod carmen;
mod error;
pub mod evaluation;
pub mod icp;
pub mod scan;
pub mod segmentation;

pub use error::{LaserError, Result};
pub use icp::{IcpOptions, IcpResult, ReferenceScan, ScanMatcher};
pub use scan::{BeamAngles, DropCounts, NoiseModel, Scan, ScanPoint};
pub use segmentation::{
    FeatureKind, LineSegment, PointFeature, ScanFeatures, SegmentationOptions, Segmenter,
    orient_segment_towards, reverse_segment, segment_scans,
};
pub mod synthetic;
pub mod testset;
