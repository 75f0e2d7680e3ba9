#![doc = include_str!("../README.md")]

mod camera;
mod carmen;
mod dataset;
mod error;
mod io;
mod landmarks;
mod manifest;
mod map;
mod mrclam;
pub mod ros2;
mod scan;
mod trajectory;

pub use camera::{
    CalibrationImage, CalibrationPattern, CameraModel, CameraSensor, ImageRecord, Pose3, TsaiCamera,
};
pub use carmen::{CarmenImportOptions, CarmenReference, CarmenStats, import_carmen};
pub use dataset::{
    CALIBRATION_FILE, Dataset, IMAGES_FILE, IMAGES_HEADER, LANDMARKS_FILE, LASER_FILE,
    MANIFEST_FILE, MAP_FILE, TRAJECTORY_FILE, WriteOptions, format_images, parse_images,
};
pub use error::{DatasetError, Result};
pub use io::{read_text, write_file_atomic};
pub use landmarks::{LANDMARKS_HEADER, RangeBearing, format_landmarks, parse_landmarks};
pub use manifest::{
    FORMAT_NAME, FORMAT_VERSION, Frames, GroundTruth, LaserSensor, Manifest, OdometryNoise,
    RangeBearingSensor, Source, SourceKind, Units,
};
pub use map::{EdgeKind, Map, VerticalEdge, Wall};
pub use mrclam::{MrclamOptions, MrclamStats, import_mrclam};
pub use scan::{ScanRecord, format_scans, parse_scans};
pub use trajectory::{Step, TRAJECTORY_HEADER, format_trajectory, parse_trajectory};
