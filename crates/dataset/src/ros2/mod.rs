//! Importer for ROS 2 bags (rosbag2 folders with MCAP or `SQLite3` storage, or one `.mcap`
//! file): laser scans, wheel odometry, the sensor's mounting from tf, and an optional ground
//! truth become a dataset.
//!
//! # What is read
//! - `sensor_msgs/msg/LaserScan` on [`Ros2ImportOptions::scan_topic`] (`/scan`): one step per
//!   scan, at its header stamp. Beam i is at `angle_min + i·angle_increment` in the laser
//!   frame (`header.frame_id`). Following REP 117 a reading is a return when it is finite
//!   and `range_min ≤ r ≤ range_max`; the dataset's `min_range` is `range_min` and its
//!   `max_range` the next double above `range_max` (the dataset's interval is half-open), or
//!   the tighter limits of the options. A reading that is no return is written as
//!   `max_range` (`+inf` and too far) or `0` (`−inf`, `NaN`, too near), both invalid for
//!   [`crate::LaserSensor::is_valid_range`]. Ranges are float32: each is widened to the double
//!   nearest its shortest round-trip decimal (float32 `1.39` → `1.39`, not
//!   `1.3899999856948853`), so a log printed in decimals and its bag give the same numbers.
//!   One laser per dataset: scans whose beam count, angles or range limits differ from the
//!   first scan's are skipped and counted.
//! - `nav_msgs/msg/Odometry` on [`Ros2ImportOptions::odom_topic`] (`/odom`): the odometric
//!   location of each step is the odometry pose (x, y and the yaw of the quaternion) at the
//!   scan's stamp, interpolated linearly between the two odometry messages around it (x, y;
//!   φ along the shorter arc) when they are at most
//!   [`Ros2ImportOptions::max_odometry_gap`] apart; a scan with no odometry around it is
//!   skipped and counted. When the messages' covariances are filled, the dataset's
//!   [`OdometryNoise`](crate::OdometryNoise) is fitted to them ([`fit_odometry_noise`]): the twist covariance
//!   (x, y, yaw block) times the step's duration squared, else the increase of the pose
//!   covariance from one step to the next (`Q_k = R(φ_k)ᵀ (P_k − J₁ P_{k−1} J₁ᵀ) R(φ_k)`,
//!   the compounding of Smith, Self and Cheeseman inverted).
//! - `tf2_msgs/msg/TFMessage` on `/tf_static` (and `/tf` for transforms that do not change):
//!   the laser's location in the robot frame is the chain of transforms from the robot frame
//!   (the odometry's `child_frame_id`, REP 105 `base_link`, or
//!   [`Ros2ImportOptions::base_frame`]) to the scan's frame; x, y, yaw become `x_rs`, z the
//!   scan plane's height. The laser must be level (roll and pitch < 0.05 rad) or upside down
//!   (roll π: the beams are mirrored into a level frame and reversed).
//! - A ground truth on [`Ros2ImportOptions::truth_topic`]: `nav_msgs/msg/Odometry`,
//!   `geometry_msgs/msg/PoseStamped` or `PoseWithCovarianceStamped`; the true location of a
//!   step is the pose at the scan's stamp (exact when a message has that stamp, else
//!   interpolated between messages at most [`Ros2ImportOptions::max_truth_gap`] apart).
//!
//! Every other topic is ignored (and named in the statistics). Times are the scans' header
//! stamps relative to the first imported one; the manifest's `time_origin` is that stamp
//! (Unix s, the exact decimal of the integer nanoseconds).
//!
//! # Bad bags
//! Each of these is an error naming the bag file, topic and message: no scan or odometry
//! messages on the topics; a topic of another type than expected; a payload that is not CDR
//! or does not decode as its type (unknown or mismatched message definition); no transform
//! between the robot frame and the laser frame; header stamps that go backwards on a topic
//! (in log-time order); a tilted laser; a truncated or malformed file.
//!
//! The messages are decoded with the serde structs of [`msgs`] and the [`cdr_encoding`]
//! crate; the storages with [`mcap`] and (feature `sqlite`) `rusqlite`.

pub mod bag;
pub mod msgs;
mod noise;

use std::collections::{BTreeMap, BTreeSet, HashMap, VecDeque};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use cps_spmodel::{Location, normalize_angle};
use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};

pub use bag::{BagFiles, BagMessage, Storage, TopicSummary, list_topics};
pub use noise::{NoiseFit, fit_odometry_noise};

use crate::dataset::Dataset;
use crate::error::{DatasetError, Result};
use crate::manifest::{Frames, GroundTruth, LaserSensor, Manifest, Source, SourceKind};
use crate::scan::ScanRecord;
use crate::trajectory::Step;
use msgs::types;

/// Options of [`import_ros2`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Ros2ImportOptions {
    /// Dataset name written to the manifest; empty → the bag's folder or file name up to its
    /// first dot.
    pub name: String,
    /// Topic of the `sensor_msgs/msg/LaserScan` messages. Default `/scan`.
    pub scan_topic: String,
    /// Topic of the `nav_msgs/msg/Odometry` messages. Default `/odom`.
    pub odom_topic: String,
    /// Topic of the ground truth (Odometry, `PoseStamped` or `PoseWithCovarianceStamped`), if
    /// any. Default none.
    pub truth_topic: Option<String>,
    /// The robot frame R; `None` (default) → the odometry's `child_frame_id`.
    pub base_frame: Option<String>,
    /// Minimum valid range (m, ≥ 0); `None` (default) → the scans' `range_min`. The larger of
    /// the two is used.
    pub min_range: Option<f64>,
    /// Maximum valid range (m, > 0, exclusive); `None` (default) → just above the scans'
    /// `range_max`. The smaller of the two is used.
    pub max_range: Option<f64>,
    /// σ of a range (m, > 0) written to the manifest. Default 0.01 m.
    pub range_sigma: f64,
    /// σ of a beam's bearing (rad, > 0) written to the manifest. Default 0.0005 rad.
    pub angle_sigma: f64,
    /// Largest spacing of the two odometry messages a scan's odometric location is
    /// interpolated between (s, > 0). Default 0.5 s.
    pub max_odometry_gap: f64,
    /// Largest spacing of the two truth messages a true location is interpolated between
    /// (s, ≥ 0; a truth message at the scan's own stamp is always used). Default 0.1 s.
    pub max_truth_gap: f64,
    /// Import at most this many scans. Default all.
    pub max_scans: Option<usize>,
}

impl Default for Ros2ImportOptions {
    fn default() -> Self {
        Ros2ImportOptions {
            name: String::new(),
            scan_topic: "/scan".to_owned(),
            odom_topic: "/odom".to_owned(),
            truth_topic: None,
            base_frame: None,
            min_range: None,
            max_range: None,
            range_sigma: 0.01,
            angle_sigma: 0.0005,
            max_odometry_gap: 0.5,
            max_truth_gap: 0.1,
            max_scans: None,
        }
    }
}

impl Ros2ImportOptions {
    /// Checks the options' ranges.
    ///
    /// # Errors
    /// [`DatasetError::Invalid`] naming the option.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &str, msg: &str| {
            Err(DatasetError::invalid(
                "ros2 import options",
                field,
                msg.to_owned(),
            ))
        };
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if self.scan_topic.is_empty() || self.odom_topic.is_empty() {
            return bad("scan_topic/odom_topic", "empty topic name");
        }
        if self.min_range.is_some_and(|v| !(v.is_finite() && v >= 0.0)) {
            return bad("min_range", "must be finite and ≥ 0");
        }
        if self.max_range.is_some_and(|v| !pos(v)) {
            return bad("max_range", "must be finite and > 0");
        }
        if !pos(self.range_sigma) || !pos(self.angle_sigma) {
            return bad("range_sigma/angle_sigma", "must be finite and > 0");
        }
        if !pos(self.max_odometry_gap) {
            return bad("max_odometry_gap", "must be finite and > 0");
        }
        if !(self.max_truth_gap.is_finite() && self.max_truth_gap >= 0.0) {
            return bad("max_truth_gap", "must be finite and ≥ 0");
        }
        Ok(())
    }
}

/// Counts of what the importer read, used and skipped.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Ros2Stats {
    /// Messages in the bag.
    pub messages: usize,
    /// Scans on the scan topic.
    pub scans_in_bag: usize,
    /// Odometry messages.
    pub odometry_messages: usize,
    /// Truth messages.
    pub truth_messages: usize,
    /// Steps written.
    pub steps: usize,
    /// Steps with a true location.
    pub steps_with_truth: usize,
    /// Scans skipped: no odometry message within `max_odometry_gap` on both sides.
    pub scans_without_odometry: usize,
    /// Scans skipped: another beam count, angles or range limits than the first scan.
    pub inconsistent_scans_skipped: usize,
    /// Readings that are no return (out of limits, ±inf, NaN).
    pub readings_dropped: usize,
    /// Where the odometry error model came from (`twist covariance`, `pose covariance`) and
    /// its fit; `None` when the covariances are not filled.
    pub odometry_noise: Option<String>,
    /// The robot frame and the laser frame.
    pub frames: (String, String),
    /// Topics that were not read.
    pub ignored_topics: Vec<String>,
}

/// A bag message kept for the import: its log time, its header stamp (ns) and the decoded
/// value.
struct Stamped<T> {
    log_time: u64,
    stamp: i64,
    index: usize,
    value: T,
}

#[derive(Clone, Copy)]
struct OdomSample {
    pose: Location,
    pose_cov: Matrix3<f64>,
    twist_cov: Matrix3<f64>,
}

fn bad(file: &Path, at: impl Into<String>, msg: impl Into<String>) -> DatasetError {
    DatasetError::invalid(file, at, msg)
}

fn decode<'a, T: Deserialize<'a>>(file: &Path, m: &BagMessage<'a>, index: usize) -> Result<T> {
    if m.encoding != "cdr" {
        return Err(bad(
            file,
            format!("topic {}", m.topic),
            format!("message encoding {:?}: only ROS 2 CDR is read", m.encoding),
        ));
    }
    msgs::decode(m.data).map_err(|e| {
        bad(
            file,
            format!("topic {} message {index}", m.topic),
            format!("does not decode as {}: {e}", m.type_name),
        )
    })
}

fn yaw_of(q: &msgs::Quaternion) -> f64 {
    q.rpy().2
}

fn location(p: &msgs::Pose) -> Location {
    Location::new(p.position.x, p.position.y, yaw_of(&p.orientation))
}

fn iso(t: &msgs::Transform) -> Isometry3<f64> {
    let q = &t.rotation;
    Isometry3::from_parts(
        Translation3::new(t.translation.x, t.translation.y, t.translation.z),
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z)),
    )
}

/// The exact decimal of `ns` nanoseconds as seconds, parsed to the nearest double.
fn seconds_exact(ns: i64) -> f64 {
    let s = format!(
        "{}{}.{:09}",
        if ns < 0 { "-" } else { "" },
        ns.unsigned_abs() / 1_000_000_000,
        ns.unsigned_abs() % 1_000_000_000
    );
    s.parse().unwrap_or(ns as f64 * 1e-9)
}

/// The double nearest the shortest decimal that round-trips `r` (see the module docs).
///
/// Fast path for |r| < 2²³ (where a float32's spacing is below 1, so the shortest decimal
/// has k ≥ 0 fractional digits): the smallest k ≤ 6 for which the k-decimal nearest `r`,
/// `round(r·10^k) / 10^k` (an exact integer divided by an exact power of ten, so correctly
/// rounded), rounds back to `r` is the shortest decimal's; otherwise the shortest decimal
/// from `ryu`, parsed (also for a tie between two k-decimals).
/// `widen_is_the_shortest_decimal` checks the two agree.
#[inline]
fn widen(buf: &mut ryu::Buffer, r: f32) -> f64 {
    const POW10: [f64; 7] = [1.0, 10.0, 100.0, 1e3, 1e4, 1e5, 1e6];
    let x = f64::from(r);
    if x.abs() < 8_388_608.0 {
        for p in POW10 {
            // x·p is exact (24 + 14 significant bits); a tie between two k-decimals goes to
            // the decimal text, which breaks it as ryu does
            let y = x * p;
            let m = y.round();
            if (m - y).abs().to_bits() == 0.5f64.to_bits() {
                break;
            }
            let d = m / p;
            if (d as f32).to_bits() == r.to_bits() {
                return d;
            }
        }
    }
    widen_decimal(buf, r)
}

/// [`widen`] through the shortest decimal text.
fn widen_decimal(buf: &mut ryu::Buffer, r: f32) -> f64 {
    buf.format_finite(r).parse().unwrap_or(f64::from(r))
}

/// Checks that the stamps of one topic's messages (ordered by log time) do not go back.
fn check_monotonic<T>(file: &Path, topic: &str, v: &[Stamped<T>]) -> Result<()> {
    for w in v.windows(2) {
        if w[1].stamp < w[0].stamp {
            return Err(bad(
                file,
                format!("topic {topic} message {}", w[1].index),
                format!(
                    "header stamp {} s is earlier than the previous message's {} s \
                     (non-monotonic stamps)",
                    seconds_exact(w[1].stamp),
                    seconds_exact(w[0].stamp)
                ),
            ));
        }
    }
    Ok(())
}

/// Interpolates a pose at `t` between the samples around it (exact at a sample's stamp).
fn interpolate<T: Copy>(
    v: &[Stamped<T>],
    t: i64,
    max_gap: i64,
    pose: impl Fn(&T) -> Location,
) -> Option<(Location, usize)> {
    let i = v.partition_point(|s| s.stamp <= t);
    if i > 0 && v[i - 1].stamp == t {
        return Some((pose(&v[i - 1].value), i - 1));
    }
    if i == 0 || i == v.len() {
        return None;
    }
    let (a, b) = (&v[i - 1], &v[i]);
    if b.stamp - a.stamp > max_gap {
        return None;
    }
    let w = (t - a.stamp) as f64 / (b.stamp - a.stamp) as f64;
    let (pa, pb) = (pose(&a.value), pose(&b.value));
    Some((
        Location::new(
            pa.x + w * (pb.x - pa.x),
            pa.y + w * (pb.y - pa.y),
            normalize_angle(pa.phi + w * normalize_angle(pb.phi - pa.phi)),
        ),
        i,
    ))
}

/// The transform of `to` in `from` through the tf tree (edges in both directions).
fn chain(
    edges: &BTreeMap<(String, String), Isometry3<f64>>,
    from: &str,
    to: &str,
) -> Option<Isometry3<f64>> {
    if from == to {
        return Some(Isometry3::identity());
    }
    let mut adj: HashMap<&str, Vec<(&str, Isometry3<f64>)>> = HashMap::new();
    for ((p, c), t) in edges {
        adj.entry(p.as_str()).or_default().push((c.as_str(), *t));
        adj.entry(c.as_str())
            .or_default()
            .push((p.as_str(), t.inverse()));
    }
    let mut seen: BTreeSet<&str> = BTreeSet::new();
    let mut queue = VecDeque::from([(from, Isometry3::identity())]);
    seen.insert(from);
    while let Some((f, t)) = queue.pop_front() {
        for (n, e) in adj.get(f).into_iter().flatten() {
            if seen.insert(n) {
                let tn = t * e;
                if *n == to {
                    return Some(tn);
                }
                queue.push_back((n, tn));
            }
        }
    }
    None
}

/// The laser geometry of a scan: beams, first angle, increment, limits (bits, to compare).
fn geometry_key(s: &msgs::LaserScan) -> (usize, u32, u32, u32, u32) {
    (
        s.ranges.len(),
        s.angle_min.to_bits(),
        s.angle_increment.to_bits(),
        s.range_min.to_bits(),
        s.range_max.to_bits(),
    )
}

/// Imports a ROS 2 bag as a dataset with a laser, a trajectory and (optionally) true
/// locations; see the module docs for what is read.
///
/// # Example
/// ```
/// use cps_dataset::ros2::{Ros2ImportOptions, import_ros2};
/// let bag = std::path::Path::new(concat!(
///     env!("CARGO_MANIFEST_DIR"),
///     "/../../data/ros2/mit-csail-first200-mcap"
/// ));
/// let options = Ros2ImportOptions {
///     truth_topic: Some("/ground_truth".into()),
///     ..Ros2ImportOptions::default()
/// };
/// let (ds, stats) = import_ros2(bag, &options)?;
/// assert_eq!((ds.steps(), stats.steps_with_truth), (200, 30));
/// assert_eq!(ds.manifest.laser.as_ref().map(|l| l.beams), Some(361));
/// # Ok::<(), cps_dataset::DatasetError>(())
/// ```
///
/// # Errors
/// Invalid options, an unreadable or bad bag (see the module docs), a dataset that does not
/// validate.
pub fn import_ros2(path: &Path, options: &Ros2ImportOptions) -> Result<(Dataset, Ros2Stats)> {
    options.validate()?;
    let bag = bag::open(path)?;
    let mut stats = Ros2Stats::default();
    let mut scans: Vec<Stamped<msgs::LaserScan>> = Vec::new();
    let mut odom: Vec<Stamped<OdomSample>> = Vec::new();
    let mut truth: Vec<Stamped<Location>> = Vec::new();
    let mut odom_frames: Option<(String, String)> = None;
    let mut truth_frame: Option<String> = None;
    let mut static_edges: BTreeMap<(String, String), Isometry3<f64>> = BTreeMap::new();
    let mut dynamic_edges: BTreeMap<(String, String), (Isometry3<f64>, bool)> = BTreeMap::new();
    let mut counts: BTreeMap<String, usize> = BTreeMap::new();
    let mut first_file: Option<PathBuf> = None;
    let truth_topic = options.truth_topic.as_deref();
    let expect = |file: &Path, m: &BagMessage<'_>, want: &[&str]| -> Result<()> {
        if want.contains(&m.type_name) {
            Ok(())
        } else {
            Err(bad(
                file,
                format!("topic {}", m.topic),
                format!(
                    "message type {:?} {}; expected {}",
                    m.type_name,
                    if m.type_name.is_empty() {
                        "(no schema)"
                    } else {
                        "is not read here"
                    },
                    want.join(" or ")
                ),
            ))
        }
    };
    bag::for_each_message(&bag, &mut |file, m| {
        if first_file.is_none() {
            first_file = Some(file.to_owned());
        }
        stats.messages += 1;
        let n = counts.entry(m.topic.to_owned()).or_default();
        let index = *n;
        *n += 1;
        if m.topic == options.scan_topic {
            expect(file, m, &[types::LASER_SCAN])?;
            let s: msgs::LaserScan = decode(file, m, index)?;
            scans.push(Stamped {
                log_time: m.log_time,
                stamp: s.header.stamp.nanos(),
                index,
                value: s,
            });
        } else if m.topic == options.odom_topic {
            expect(file, m, &[types::ODOMETRY])?;
            let o: msgs::Odometry = decode(file, m, index)?;
            if !o.pose.pose.orientation.is_valid() {
                return Err(bad(
                    file,
                    format!("topic {} message {index}", m.topic),
                    "orientation quaternion is zero or not finite",
                ));
            }
            let frames = (o.header.frame_id.clone(), o.child_frame_id.clone());
            match &odom_frames {
                None => odom_frames = Some(frames),
                Some(f) if *f != frames => {
                    return Err(bad(
                        file,
                        format!("topic {} message {index}", m.topic),
                        format!(
                            "frames {} → {}, earlier messages {} → {}: one odometry per bag",
                            frames.0, frames.1, f.0, f.1
                        ),
                    ));
                }
                Some(_) => {}
            }
            let finite = |c: Matrix3<f64>| {
                if c.iter().all(|v| v.is_finite()) {
                    c
                } else {
                    Matrix3::zeros()
                }
            };
            odom.push(Stamped {
                log_time: m.log_time,
                stamp: o.header.stamp.nanos(),
                index,
                value: OdomSample {
                    pose: location(&o.pose.pose),
                    pose_cov: finite(o.pose.covariance.planar()),
                    twist_cov: finite(o.twist.covariance.planar()),
                },
            });
        } else if Some(m.topic) == truth_topic {
            expect(
                file,
                m,
                &[
                    types::ODOMETRY,
                    types::POSE_STAMPED,
                    types::POSE_WITH_COVARIANCE_STAMPED,
                ],
            )?;
            let (header, pose) = match m.type_name {
                types::ODOMETRY => {
                    let o: msgs::Odometry = decode(file, m, index)?;
                    (o.header, o.pose.pose)
                }
                types::POSE_STAMPED => {
                    let p: msgs::PoseStamped = decode(file, m, index)?;
                    (p.header, p.pose)
                }
                _ => {
                    let p: msgs::PoseWithCovarianceStamped = decode(file, m, index)?;
                    (p.header, p.pose.pose)
                }
            };
            if !pose.orientation.is_valid() {
                return Err(bad(
                    file,
                    format!("topic {} message {index}", m.topic),
                    "orientation quaternion is zero or not finite",
                ));
            }
            truth_frame.get_or_insert(header.frame_id.clone());
            truth.push(Stamped {
                log_time: m.log_time,
                stamp: header.stamp.nanos(),
                index,
                value: location(&pose),
            });
        } else if m.topic == "/tf_static" || m.topic == "/tf" {
            expect(file, m, &[types::TF_MESSAGE])?;
            let tf: msgs::TfMessage = decode(file, m, index)?;
            for t in tf.transforms {
                if !t.transform.rotation.is_valid() {
                    return Err(bad(
                        file,
                        format!("topic {} message {index}", m.topic),
                        format!(
                            "transform {} → {}: rotation quaternion is zero or not finite",
                            t.header.frame_id, t.child_frame_id
                        ),
                    ));
                }
                let key = (t.header.frame_id.clone(), t.child_frame_id.clone());
                let x = iso(&t.transform);
                if m.topic == "/tf_static" {
                    static_edges.insert(key, x);
                } else {
                    // /tf: a transform that never changes (a fixed joint published as dynamic).
                    let e = dynamic_edges.entry(key).or_insert((x, true));
                    if e.1 {
                        let d = e.0.inverse() * x;
                        e.1 = d.translation.vector.norm() < 1e-9 && d.rotation.angle() < 1e-9;
                    }
                }
            }
        }
        Ok(())
    })?;
    let file = first_file.unwrap_or_else(|| bag.path.clone());
    let read: BTreeSet<&str> = [
        options.scan_topic.as_str(),
        options.odom_topic.as_str(),
        "/tf",
        "/tf_static",
    ]
    .into_iter()
    .chain(truth_topic)
    .collect();
    stats.ignored_topics = counts
        .keys()
        .filter(|t| !read.contains(t.as_str()))
        .cloned()
        .collect();
    stats.scans_in_bag = scans.len();
    stats.odometry_messages = odom.len();
    stats.truth_messages = truth.len();
    if scans.is_empty() {
        return Err(bad(
            &file,
            format!("topic {}", options.scan_topic),
            format!(
                "no sensor_msgs/msg/LaserScan messages (topics in the bag: {})",
                topic_list(&counts)
            ),
        ));
    }
    if odom.is_empty() {
        return Err(bad(
            &file,
            format!("topic {}", options.odom_topic),
            format!(
                "no nav_msgs/msg/Odometry messages (topics in the bag: {})",
                topic_list(&counts)
            ),
        ));
    }
    if let Some(t) = truth_topic
        && truth.is_empty()
    {
        return Err(bad(
            &file,
            format!("topic {t}"),
            format!(
                "no ground-truth messages (topics in the bag: {})",
                topic_list(&counts)
            ),
        ));
    }
    scans.sort_by_key(|s| s.log_time);
    odom.sort_by_key(|s| s.log_time);
    truth.sort_by_key(|s| s.log_time);
    check_monotonic(&file, &options.scan_topic, &scans)?;
    check_monotonic(&file, &options.odom_topic, &odom)?;
    if let Some(t) = truth_topic {
        check_monotonic(&file, t, &truth)?;
    }
    // Equal odometry stamps: the later message wins.
    odom.dedup_by(|b, a| {
        if a.stamp == b.stamp {
            std::mem::swap(a, b);
            true
        } else {
            false
        }
    });
    truth.dedup_by(|b, a| {
        if a.stamp == b.stamp {
            std::mem::swap(a, b);
            true
        } else {
            false
        }
    });

    // Frames and the laser's mounting.
    let (odom_frame, odom_child) = odom_frames.unwrap_or_default();
    let base = options
        .base_frame
        .clone()
        .unwrap_or_else(|| odom_child.clone());
    let laser_frame = scans[0].value.header.frame_id.clone();
    let mut edges = static_edges;
    for (k, (x, constant)) in dynamic_edges {
        if constant {
            edges.entry(k).or_insert(x);
        }
    }
    let Some(x_bl) = chain(&edges, &base, &laser_frame) else {
        return Err(bad(
            &file,
            "/tf_static",
            format!(
                "no transform from the robot frame {base:?} to the laser frame {laser_frame:?} \
                 on /tf_static (or a constant one on /tf): missing tf{}",
                if edges.is_empty() {
                    String::new()
                } else {
                    format!(
                        " (transforms in the bag: {})",
                        edges
                            .keys()
                            .map(|(p, c)| format!("{p} → {c}"))
                            .collect::<Vec<_>>()
                            .join(", ")
                    )
                }
            ),
        ));
    };
    // The odometry pose is of `odom_child`; the robot frame may be another one rigidly
    // attached to it.
    let Some(x_cb) = chain(&edges, &odom_child, &base) else {
        return Err(bad(
            &file,
            "/tf_static",
            format!(
                "no transform from the odometry's child frame {odom_child:?} to the robot frame \
                 {base:?}: missing tf"
            ),
        ));
    };
    let planar = |x: &Isometry3<f64>| {
        let (_, _, yaw) = x.rotation.euler_angles();
        Location::new(x.translation.x, x.translation.y, yaw)
    };
    let x_cb2 = planar(&x_cb);
    let (roll, pitch, _) = x_bl.rotation.euler_angles();
    let level = |a: f64| a.abs() < 0.05;
    let mirrored = if level(roll) && level(pitch) {
        false
    } else if level(normalize_angle(roll - std::f64::consts::PI)) && level(pitch) {
        true
    } else {
        return Err(bad(
            &file,
            "/tf_static",
            format!(
                "the laser frame {laser_frame:?} is tilted in {base:?} (roll {roll:.3} rad, \
                 pitch {pitch:.3} rad): a level (or upside-down) 2D laser is needed"
            ),
        ));
    };
    // An upside-down laser: bearing b in its frame is −b in a level frame at the same place.
    let x_rs = if mirrored {
        let (_, _, yaw) = (x_bl.rotation
            * UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0))
        .euler_angles();
        Location::new(x_bl.translation.x, x_bl.translation.y, yaw)
    } else {
        planar(&x_bl)
    };
    stats.frames = (base.clone(), laser_frame.clone());

    // The laser: the first scan's geometry.
    let s0 = &scans[0].value;
    let key0 = geometry_key(s0);
    let beams = s0.ranges.len();
    if beams == 0 {
        return Err(bad(
            &file,
            format!("topic {} message 0", options.scan_topic),
            "a scan without ranges",
        ));
    }
    let mut ryu_buf = ryu::Buffer::new();
    let angle_min = if s0.angle_min.is_finite() {
        widen(&mut ryu_buf, s0.angle_min)
    } else {
        f64::NAN
    };
    let increment = if s0.angle_increment.is_finite() {
        widen(&mut ryu_buf, s0.angle_increment)
    } else {
        f64::NAN
    };
    if !(angle_min.is_finite() && increment.is_finite() && s0.range_max.is_finite())
        || (beams > 1 && increment == 0.0)
    {
        return Err(bad(
            &file,
            format!("topic {} message {}", options.scan_topic, scans[0].index),
            format!(
                "scan geometry angle_min {}, angle_increment {}, range_max {}: not usable",
                s0.angle_min, s0.angle_increment, s0.range_max
            ),
        ));
    }
    let sign = if mirrored { -1.0 } else { 1.0 };
    let reverse = sign * increment < 0.0;
    let last = angle_min + (beams - 1) as f64 * increment;
    let first_angle = if reverse {
        sign * last
    } else {
        sign * angle_min
    };
    let angle_increment = (sign * increment).abs();
    let bag_min = widen(&mut ryu_buf, s0.range_min.max(0.0));
    let bag_max = widen(&mut ryu_buf, s0.range_max);
    let min_range = options.min_range.map_or(bag_min, |m| m.max(bag_min));
    let max_range = options
        .max_range
        .map_or(bag_max.next_up(), |m| m.min(bag_max.next_up()));
    if min_range >= max_range {
        return Err(bad(
            &file,
            format!("topic {}", options.scan_topic),
            format!("range limits [{min_range}, {max_range}) are empty"),
        ));
    }

    let name = if options.name.is_empty() {
        path.file_name()
            .map(|f| f.to_string_lossy())
            .map(|f| f.split('.').next().unwrap_or("ros2").to_owned())
            .filter(|f| !f.is_empty())
            .unwrap_or_else(|| "ros2".to_owned())
    } else {
        options.name.clone()
    };
    let inputs = bag
        .files
        .iter()
        .map(|(p, _)| {
            p.file_name()
                .map_or_else(String::new, |f| f.to_string_lossy().into_owned())
        })
        .collect();
    let mut m = Manifest::new(
        name,
        Source {
            kind: SourceKind::Other,
            origin: "ROS 2 bag".to_owned(),
            seed: None,
            inputs,
        },
    );
    m.frames = Frames {
        world: match (&truth_frame, truth_topic) {
            (Some(f), Some(t)) => format!("W: the ground truth's frame {f:?} ({t})"),
            _ => "W: none (no ground truth)".to_owned(),
        },
        odometry: format!(
            "O: the odometry frame {odom_frame:?} ({})",
            options.odom_topic
        ),
        robot: format!("R: {base:?} (REP 105: x forward, y left, z up)"),
    };
    if let Some(t) = truth_topic {
        m.ground_truth = Some(GroundTruth {
            source: format!("ROS 2 topic {t}; σ unknown (0 here)"),
            sigma_xy: 0.0,
            sigma_phi: 0.0,
        });
    }
    m.laser = Some(LaserSensor {
        model: format!("ROS 2 LaserScan ({laser_frame})"),
        x_rs,
        height: x_bl.translation.z,
        beams,
        first_angle,
        angle_increment,
        min_range,
        max_range,
        range_sigma: options.range_sigma,
        angle_sigma: options.angle_sigma,
    });
    let mut ds = Dataset::new(m);

    // Steps.
    let max_odom_gap = (options.max_odometry_gap * 1e9).round() as i64;
    let max_truth_gap = (options.max_truth_gap * 1e9).round() as i64;
    let mut t0: Option<i64> = None;
    let mut odom_index: Vec<usize> = Vec::new();
    for s in &scans {
        if options.max_scans.is_some_and(|m| ds.steps() >= m) {
            break;
        }
        if geometry_key(&s.value) != key0 {
            stats.inconsistent_scans_skipped += 1;
            continue;
        }
        let Some((o, oi)) = interpolate(&odom, s.stamp, max_odom_gap, |o| o.pose) else {
            stats.scans_without_odometry += 1;
            continue;
        };
        let odometry = {
            let x = o.compose(&x_cb2);
            Location::new(x.x, x.y, normalize_angle(x.phi))
        };
        let truth = if truth_topic.is_some() {
            interpolate(&truth, s.stamp, max_truth_gap, |p| *p)
                .map(|(x, _)| Location::new(x.x, x.y, normalize_angle(x.phi)))
        } else {
            None
        };
        let origin = *t0.get_or_insert(s.stamp);
        let time = (s.stamp - origin) as f64 / 1e9;
        let step = ds.push_step(Step {
            time,
            nominal: None,
            odometry,
            truth,
        });
        odom_index.push(oi);
        let mut ranges = Vec::with_capacity(beams);
        let (lo, hi) = (s.value.range_min, s.value.range_max);
        for &r in &s.value.ranges {
            let v = if r.is_finite() && r >= lo && r <= hi {
                widen(&mut ryu_buf, r)
            } else if r == f32::INFINITY || r > hi {
                max_range
            } else {
                0.0
            };
            ranges.push(v);
        }
        if reverse {
            ranges.reverse();
        }
        stats.readings_dropped += ranges
            .iter()
            .filter(|&&r| !(r >= min_range && r < max_range && r > 0.0))
            .count();
        let intensities = (s.value.intensities.len() == beams).then(|| {
            let mut v: Vec<f64> = s.value.intensities.iter().map(|&i| f64::from(i)).collect();
            if reverse {
                v.reverse();
            }
            v
        });
        ds.scans.push(ScanRecord {
            step,
            time,
            ranges,
            intensities: intensities.filter(|v| v.iter().all(|x| x.is_finite())),
        });
    }
    if ds.steps() == 0 {
        return Err(bad(
            &file,
            format!("topic {}", options.odom_topic),
            format!(
                "no scan has odometry within {} s on both sides (scans {} s to {} s, odometry \
                 {} s to {} s)",
                options.max_odometry_gap,
                seconds_exact(scans[0].stamp),
                seconds_exact(scans[scans.len() - 1].stamp),
                seconds_exact(odom[0].stamp),
                seconds_exact(odom[odom.len() - 1].stamp)
            ),
        ));
    }
    ds.manifest.time_origin = t0.map(seconds_exact);

    // The odometry error model from the reported covariances.
    let (noise, from) = odometry_noise(&ds, &odom, &odom_index);
    if let Some(fit) = &noise {
        stats.odometry_noise = Some(format!(
            "fitted to the {from} of {} steps (relative residual {:.3})",
            fit.samples, fit.relative_residual
        ));
    }
    ds.manifest.odometry = noise.map(|f| f.noise);

    stats.steps = ds.steps();
    stats.steps_with_truth = ds.trajectory.iter().filter(|s| s.truth.is_some()).count();
    let mut d = String::new();
    let _ = write!(
        d,
        "ROS 2 bag {}: {} of {} scans on {} imported ({} without odometry, {} of another \
         geometry skipped), odometry {} ({} messages), laser {laser_frame} in {base}{}; {} \
         readings no return",
        path.file_name()
            .map_or_else(String::new, |f| f.to_string_lossy().into_owned()),
        stats.steps,
        stats.scans_in_bag,
        options.scan_topic,
        stats.scans_without_odometry,
        stats.inconsistent_scans_skipped,
        options.odom_topic,
        stats.odometry_messages,
        if mirrored { " (upside down)" } else { "" },
        stats.readings_dropped
    );
    if let Some(t) = truth_topic {
        let _ = write!(d, "; truth {t} at {} steps", stats.steps_with_truth);
    }
    if !stats.ignored_topics.is_empty() {
        let _ = write!(d, "; ignored {}", stats.ignored_topics.join(", "));
    }
    ds.manifest.description = d;
    ds.validate()?;
    Ok((ds, stats))
}

fn topic_list(counts: &BTreeMap<String, usize>) -> String {
    if counts.is_empty() {
        "none".to_owned()
    } else {
        counts
            .iter()
            .map(|(t, n)| format!("{t} ({n})"))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// Fits the odometry model to the covariances of the odometry messages used by the steps.
fn odometry_noise(
    ds: &Dataset,
    odom: &[Stamped<OdomSample>],
    used: &[usize],
) -> (Option<NoiseFit>, &'static str) {
    let twist = used
        .iter()
        .any(|&i| odom[i].value.twist_cov.iter().any(|v| *v != 0.0));
    let pose = used
        .iter()
        .any(|&i| odom[i].value.pose_cov.iter().any(|v| *v != 0.0));
    let mut samples = Vec::new();
    for k in 1..ds.trajectory.len() {
        let (a, b) = (&ds.trajectory[k - 1], &ds.trajectory[k]);
        let u = a.odometry.inverse().compose(&b.odometry);
        let (oa, ob) = (&odom[used[k - 1]].value, &odom[used[k]].value);
        let q = if twist {
            let dt = b.time - a.time;
            ob.twist_cov * (dt * dt)
        } else if pose {
            let (xa, xb) = (a.odometry, b.odometry);
            let j1 = Matrix3::new(
                1.0,
                0.0,
                -(xb.y - xa.y),
                0.0,
                1.0,
                xb.x - xa.x,
                0.0,
                0.0,
                1.0,
            );
            let (s, c) = xb.phi.sin_cos();
            let r = Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0);
            let q = r.transpose() * (ob.pose_cov - j1 * oa.pose_cov * j1.transpose()) * r;
            (q + q.transpose()) * 0.5
        } else {
            continue;
        };
        samples.push((u, q));
    }
    let from = if twist {
        "twist covariance"
    } else {
        "pose covariance"
    };
    (fit_odometry_noise(&samples), from)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn check(r: f32) {
        let mut b = ryu::Buffer::new();
        let (fast, text) = (widen(&mut b, r), widen_decimal(&mut b, r));
        assert_eq!(fast.to_bits(), text.to_bits(), "{r:e}: {fast} vs {text}");
        assert_eq!((fast as f32).to_bits(), r.to_bits());
    }

    #[test]
    fn widen_is_the_shortest_decimal_on_range_like_values() {
        // every centimetre and millimetre reading up to 100 m, and their neighbours
        for i in 0..100_000u32 {
            let r = i as f32 / 1000.0;
            check(r);
            check(f32::from_bits(r.to_bits() + 1));
            check(-r);
        }
        for r in [
            0.0,
            1e-7,
            3.0e-5,
            81.91,
            1.5707964,
            8_388_607.5,
            8_388_608.0,
            1e8,
            3.4e38,
        ] {
            check(r);
        }
    }

    proptest! {
        #[test]
        fn widen_is_the_shortest_decimal(bits in any::<u32>()) {
            let r = f32::from_bits(bits);
            prop_assume!(r.is_finite());
            check(r);
        }
    }

    #[test]
    fn stamps_as_exact_decimals() {
        assert_eq!(
            seconds_exact(1_134_864_629_895_182_000).to_bits(),
            1_134_864_629.895_182f64.to_bits()
        );
        assert_eq!(seconds_exact(-1_500_000_000).to_bits(), (-1.5f64).to_bits());
    }
}
