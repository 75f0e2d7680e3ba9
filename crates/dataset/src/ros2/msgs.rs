//! The ROS 2 message types the importer reads, as serde structs in the field order of their
//! `.msg` definitions (ROS 2 Humble and later; the types have not changed since Foxy), and
//! their CDR decoding with [`cdr_encoding`].
//!
//! A ROS 2 CDR payload is a 4-byte encapsulation header (`00 01` little-endian, `00 00`
//! big-endian, then two option bytes) followed by the plain (`XCDR1`) CDR stream, whose
//! alignment is counted from the end of the header. [`decode`] checks the header, decodes the
//! stream and refuses a payload that leaves more than the final alignment padding unread (a
//! message of another layout under the same type name).
//!
//! The structs also serialise ([`encode`]), which the tests use to write bags.

use serde::de::{self, SeqAccess, Visitor};
use serde::ser::SerializeTuple;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// `builtin_interfaces/msg/Time`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Time {
    /// Seconds (of the Unix epoch for wall-clock stamps).
    pub sec: i32,
    /// Nanoseconds, 0 ≤ nanosec < 10⁹.
    pub nanosec: u32,
}

impl Time {
    /// The stamp in integer nanoseconds.
    pub fn nanos(&self) -> i64 {
        i64::from(self.sec) * 1_000_000_000 + i64::from(self.nanosec)
    }

    /// The stamp of `ns` nanoseconds.
    pub fn from_nanos(ns: i64) -> Time {
        Time {
            sec: ns.div_euclid(1_000_000_000) as i32,
            nanosec: ns.rem_euclid(1_000_000_000) as u32,
        }
    }
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Header {
    /// Acquisition time.
    pub stamp: Time,
    /// Frame the data is expressed in.
    pub frame_id: String,
}

/// `sensor_msgs/msg/LaserScan` (REP 117: `±inf`/`NaN` and readings outside
/// `[range_min, range_max]` are not returns).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LaserScan {
    /// Stamp of the first beam; `frame_id` the laser frame.
    pub header: Header,
    /// Bearing of the first beam (rad).
    pub angle_min: f32,
    /// Bearing of the last beam (rad).
    pub angle_max: f32,
    /// Bearing step (rad).
    pub angle_increment: f32,
    /// Time between beams (s).
    pub time_increment: f32,
    /// Time between scans (s).
    pub scan_time: f32,
    /// Minimum valid range (m).
    pub range_min: f32,
    /// Maximum valid range (m).
    pub range_max: f32,
    /// Ranges (m).
    pub ranges: Vec<f32>,
    /// Intensities (device units), empty or one per beam.
    pub intensities: Vec<f32>,
}

/// `geometry_msgs/msg/Point`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Point {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// z (m).
    pub z: f64,
}

/// `geometry_msgs/msg/Vector3`.
pub type Vector3 = Point;

/// `geometry_msgs/msg/Quaternion`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

impl Quaternion {
    /// The rotation about z by `yaw` (rad).
    pub fn from_yaw(yaw: f64) -> Quaternion {
        let (s, c) = (0.5 * yaw).sin_cos();
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: s,
            w: c,
        }
    }

    /// Roll, pitch, yaw (rad; ZYX Euler angles) of the (normalised) quaternion.
    pub fn rpy(&self) -> (f64, f64, f64) {
        let n = (self.x * self.x + self.y * self.y + self.z * self.z + self.w * self.w).sqrt();
        let (x, y, z, w) = (self.x / n, self.y / n, self.z / n, self.w / n);
        let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
        let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
        let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
        (roll, pitch, yaw)
    }

    /// Whether the four components are finite and not all zero.
    pub fn is_valid(&self) -> bool {
        let n = self.x * self.x + self.y * self.y + self.z * self.z + self.w * self.w;
        n.is_finite() && n > 1e-12
    }
}

/// `geometry_msgs/msg/Pose`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Position (m).
    pub position: Point,
    /// Orientation.
    pub orientation: Quaternion,
}

/// A row-major 6 × 6 covariance (`float64[36]`: x, y, z, rotation about x, y, z), a CDR
/// fixed-size array (no length prefix).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Covariance(pub [f64; 36]);

impl Default for Covariance {
    fn default() -> Self {
        Covariance([0.0; 36])
    }
}

impl Covariance {
    /// The 3 × 3 block of x, y and the rotation about z (indices 0, 1, 5).
    pub fn planar(&self) -> nalgebra::Matrix3<f64> {
        const I: [usize; 3] = [0, 1, 5];
        nalgebra::Matrix3::from_fn(|r, c| self.0[6 * I[r] + I[c]])
    }

    /// Whether any of the planar block's entries is non-zero ("filled").
    pub fn is_filled(&self) -> bool {
        self.planar().iter().any(|v| *v != 0.0)
    }
}

impl Serialize for Covariance {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut t = s.serialize_tuple(36)?;
        for v in &self.0 {
            t.serialize_element(v)?;
        }
        t.end()
    }
}

impl<'de> Deserialize<'de> for Covariance {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Covariance;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("36 float64")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Covariance, A::Error> {
                let mut c = [0.0; 36];
                for (i, v) in c.iter_mut().enumerate() {
                    *v = seq
                        .next_element()?
                        .ok_or_else(|| de::Error::invalid_length(i, &self))?;
                }
                Ok(Covariance(c))
            }
        }
        d.deserialize_tuple(36, V)
    }
}

/// `geometry_msgs/msg/PoseWithCovariance`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovariance {
    /// The pose.
    pub pose: Pose,
    /// Its covariance (m², m·rad, rad²).
    pub covariance: Covariance,
}

/// `geometry_msgs/msg/Twist`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Twist {
    /// Linear velocity (m/s).
    pub linear: Vector3,
    /// Angular velocity (rad/s).
    pub angular: Vector3,
}

/// `geometry_msgs/msg/TwistWithCovariance`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct TwistWithCovariance {
    /// The twist.
    pub twist: Twist,
    /// Its covariance ((m/s)², (rad/s)²).
    pub covariance: Covariance,
}

/// `nav_msgs/msg/Odometry`: the pose of `child_frame_id` in `header.frame_id`, the twist in
/// `child_frame_id`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Odometry {
    /// Stamp; `frame_id` the odometry frame (`odom`).
    pub header: Header,
    /// The robot's frame (`base_link`).
    pub child_frame_id: String,
    /// Pose of the robot in the odometry frame.
    pub pose: PoseWithCovariance,
    /// Velocity of the robot in its own frame.
    pub twist: TwistWithCovariance,
}

/// `geometry_msgs/msg/Transform`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    /// Translation (m).
    pub translation: Vector3,
    /// Rotation.
    pub rotation: Quaternion,
}

/// `geometry_msgs/msg/TransformStamped`: `child_frame_id` in `header.frame_id`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    /// Stamp; `frame_id` the parent frame.
    pub header: Header,
    /// The child frame.
    pub child_frame_id: String,
    /// The child frame's pose in the parent frame.
    pub transform: Transform,
}

/// `tf2_msgs/msg/TFMessage`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TfMessage {
    /// The transforms.
    pub transforms: Vec<TransformStamped>,
}

/// `geometry_msgs/msg/PoseStamped`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseStamped {
    /// Stamp and frame of the pose.
    pub header: Header,
    /// The pose.
    pub pose: Pose,
}

/// `geometry_msgs/msg/PoseWithCovarianceStamped`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovarianceStamped {
    /// Stamp and frame of the pose.
    pub header: Header,
    /// The pose and its covariance.
    pub pose: PoseWithCovariance,
}

/// Type names of the messages read.
pub mod types {
    /// `sensor_msgs/msg/LaserScan`.
    pub const LASER_SCAN: &str = "sensor_msgs/msg/LaserScan";
    /// `nav_msgs/msg/Odometry`.
    pub const ODOMETRY: &str = "nav_msgs/msg/Odometry";
    /// `tf2_msgs/msg/TFMessage`.
    pub const TF_MESSAGE: &str = "tf2_msgs/msg/TFMessage";
    /// `geometry_msgs/msg/PoseStamped`.
    pub const POSE_STAMPED: &str = "geometry_msgs/msg/PoseStamped";
    /// `geometry_msgs/msg/PoseWithCovarianceStamped`.
    pub const POSE_WITH_COVARIANCE_STAMPED: &str = "geometry_msgs/msg/PoseWithCovarianceStamped";
}

/// Why a payload does not decode.
#[derive(Debug, thiserror::Error)]
pub enum CdrError {
    /// Fewer than the 4 bytes of the encapsulation header.
    #[error("payload of {0} bytes: no CDR encapsulation header")]
    NoHeader(usize),
    /// An encapsulation other than plain CDR (e.g. `XCDR2`, `PL_CDR`).
    #[error("CDR encapsulation {0:02x}{1:02x} not supported (plain CDR 0000/0001 only)")]
    Encapsulation(u8, u8),
    /// The stream does not decode as the type.
    #[error("{0}")]
    Decode(#[from] cdr_encoding::Error),
    /// The type decoded but bytes are left over: another layout.
    #[error("{left} of {len} bytes left after decoding: not this message type's layout")]
    Trailing {
        /// Bytes left unread.
        left: usize,
        /// Payload length (without the header).
        len: usize,
    },
}

/// Decodes a ROS 2 CDR payload (encapsulation header included).
///
/// # Errors
/// [`CdrError`] when the header is missing or unsupported, the stream is cut or malformed,
/// or more than 7 bytes (alignment padding) are left over.
pub fn decode<'de, T: Deserialize<'de>>(data: &'de [u8]) -> Result<T, CdrError> {
    if data.len() < 4 {
        return Err(CdrError::NoHeader(data.len()));
    }
    let body = &data[4..];
    let (value, used) = match (data[0], data[1]) {
        (0, 1) => cdr_encoding::from_bytes::<T, byteorder::LittleEndian>(body)?,
        (0, 0) => cdr_encoding::from_bytes::<T, byteorder::BigEndian>(body)?,
        (a, b) => return Err(CdrError::Encapsulation(a, b)),
    };
    let left = body.len().saturating_sub(used);
    if left > 7 {
        return Err(CdrError::Trailing {
            left,
            len: body.len(),
        });
    }
    Ok(value)
}

/// Encodes a message as a little-endian ROS 2 CDR payload (header `00 01 00 00`).
///
/// # Errors
/// [`CdrError::Decode`] if serde refuses the value.
pub fn encode<T: Serialize>(value: &T) -> Result<Vec<u8>, CdrError> {
    let body = cdr_encoding::to_vec::<T, byteorder::LittleEndian>(value)?;
    let mut out = Vec::with_capacity(body.len() + 4);
    out.extend_from_slice(&[0, 1, 0, 0]);
    out.extend_from_slice(&body);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_layout_check() {
        let m = Odometry {
            header: Header {
                stamp: Time::from_nanos(1_134_864_629_895_182_000),
                frame_id: "odom".into(),
            },
            child_frame_id: "base_link".into(),
            pose: PoseWithCovariance {
                pose: Pose {
                    position: Point {
                        x: 1.5,
                        y: -2.0,
                        z: 0.0,
                    },
                    orientation: Quaternion::from_yaw(0.3),
                },
                covariance: Covariance([0.25; 36]),
            },
            twist: TwistWithCovariance::default(),
        };
        let bytes = encode(&m).unwrap();
        // header, stamp 8, "odom" 4+5 → 17, pad to 20, "base_link" 4+10 → 34, pad to 40,
        // then 7 + 36 + 6 + 36 float64.
        assert_eq!(bytes.len(), 4 + 40 + 8 * (7 + 36 + 6 + 36));
        let back: Odometry = decode(&bytes).unwrap();
        assert_eq!(back, m);
        assert_eq!(back.header.stamp.nanos(), 1_134_864_629_895_182_000);
        // An odometry payload is not a laser scan.
        assert!(decode::<LaserScan>(&bytes).is_err());
        // A cut payload does not decode.
        assert!(decode::<Odometry>(&bytes[..bytes.len() - 8]).is_err());
        assert!(matches!(
            decode::<Odometry>(&[0, 1]),
            Err(CdrError::NoHeader(2))
        ));
        let mut xcdr2 = bytes.clone();
        xcdr2[1] = 0x07;
        assert!(matches!(
            decode::<Odometry>(&xcdr2),
            Err(CdrError::Encapsulation(0, 7))
        ));
    }

    #[test]
    fn yaw_of_a_quaternion() {
        for yaw in [-3.1, -1.0, 0.0, 0.5, 3.1] {
            let (r, p, y) = Quaternion::from_yaw(yaw).rpy();
            assert!(r.abs() < 1e-15 && p.abs() < 1e-15 && (y - yaw).abs() < 1e-14);
        }
    }
}
