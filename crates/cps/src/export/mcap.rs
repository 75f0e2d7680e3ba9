//! A run as an MCAP recording in Foxglove's well-known schemas (protobuf, from the
//! [`foxglove`] crate), so that the Foxglove app plays it back with no configuration
//! (`docs/foxglove-layout.json` arranges the panels).
//!
//! The recording is made after the run from the experiments' results (estimates with their
//! covariances, per-step records, the dataset's scans, truth and odometry) and, for the map
//! as it grows, from the [`MapGrowth`] snapshots a caller collects with the laser
//! experiment's progress callback. Every message is stamped with the step's time
//! (`time_origin + time` when the dataset knows its Unix origin, else from 0).
//!
//! | topic | schema | what |
//! |---|---|---|
//! | `/tf` | `foxglove.FrameTransforms` | `world → <exp>/robot` (estimate), `world → truth/robot`, `world → odometry/robot` per step; `<exp>/robot → <exp>/laser` (the laser's mounting) once |
//! | `/<exp>/scan` | `foxglove.LaserScan` | the step's scan in `<exp>/laser` (no returns as NaN) |
//! | `/<exp>/pose`, `/truth/pose`, `/odometry/pose` | `foxglove.PoseInFrame` | the step's location in `world` |
//! | `/<exp>/path`, `/truth/path`, `/odometry/path` | `foxglove.PosesInFrame` | the trajectory so far, every `stride` steps and at the last step |
//! | `/<exp>/ellipse` | `foxglove.SceneUpdate` | the 2σ ellipse of the estimate's (x, y) |
//! | `/laser_ekf/map` | `foxglove.SceneUpdate` | the map's segments (and points), every `stride` steps and at the last step |
//! | `/monocular_eif/rays` | `foxglove.SceneUpdate` | the step's camera rays from the estimated camera, paired green, unpaired grey |
//! | `/map/prior` | `foxglove.SceneUpdate` | the a priori map (walls, vertical edges), once |
//!
//! `<exp>` is `laser_ekf` or `monocular_eif`. The stride is `⌈steps / 100⌉`, so that the
//! paths and the map take `O(steps)` space, not `O(steps²)`.

use std::collections::BTreeMap;
use std::io::Cursor;
use std::path::Path;
use std::sync::Arc;

use cps_dataset::Dataset;
use cps_spmodel::Location;
use foxglove::messages::{
    Color, FrameTransform, FrameTransforms, LaserScan, LinePrimitive, Point3, Pose, PoseInFrame,
    PosesInFrame, Quaternion, SceneEntity, SceneUpdate, SpherePrimitive, Timestamp, Vector3,
    line_primitive,
};
use foxglove::{Channel, Context, Encode};
use serde::{Deserialize, Serialize};

use super::{MapFeature, MapGrowth, stride};
use crate::eval::StepEstimate;
use crate::experiments::laser_ekf::LaserEkfResult;
use crate::experiments::monocular_eif::MonocularEifResult;

/// Errors of the export.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The Foxglove writer failed.
    #[error("cannot write the MCAP recording {path}: {source}")]
    Writer {
        /// The output file.
        path: String,
        /// The writer's error.
        #[source]
        source: foxglove::FoxgloveError,
    },
    /// The file could not be written.
    #[error(transparent)]
    Output(#[from] crate::io::OutputError),
    /// The file could not be read back.
    #[error("{path}: {message}")]
    Read {
        /// The file.
        path: String,
        /// What is wrong.
        message: String,
    },
}

/// What [`write_mcap`] wrote: messages per topic.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ExportSummary {
    /// Messages per topic.
    pub messages: BTreeMap<String, usize>,
    /// File size (bytes).
    pub bytes: usize,
}

struct Writer {
    ctx: Arc<Context>,
    counts: BTreeMap<String, usize>,
}

impl Writer {
    fn channel<T: Encode>(&self, topic: &str) -> Channel<T> {
        self.ctx.channel_builder(topic).build::<T>()
    }

    fn log<T: Encode>(&mut self, ch: &Channel<T>, msg: &T, ns: u64) {
        ch.log_with_time(msg, ns);
        *self.counts.entry(ch.topic().to_owned()).or_default() += 1;
    }
}

fn ts(ns: u64) -> Timestamp {
    Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

fn quat(phi: f64) -> Quaternion {
    let (s, c) = (0.5 * phi).sin_cos();
    Quaternion {
        x: 0.0,
        y: 0.0,
        z: s,
        w: c,
    }
}

fn pose(x: &Location) -> Pose {
    Pose {
        position: Some(Vector3 {
            x: x.x,
            y: x.y,
            z: 0.0,
        }),
        orientation: Some(quat(x.phi)),
    }
}

fn p3(x: f64, y: f64) -> Point3 {
    Point3 { x, y, z: 0.0 }
}

fn color(r: f64, g: f64, b: f64) -> Color {
    Color { r, g, b, a: 1.0 }
}

fn transform(ns: u64, parent: &str, child: &str, x: &Location) -> FrameTransform {
    FrameTransform {
        timestamp: Some(ts(ns)),
        parent_frame_id: parent.to_owned(),
        child_frame_id: child.to_owned(),
        translation: Some(Vector3 {
            x: x.x,
            y: x.y,
            z: 0.0,
        }),
        rotation: Some(quat(x.phi)),
    }
}

fn line(
    kind: line_primitive::Type,
    points: Vec<Point3>,
    c: Color,
    thickness: f64,
) -> LinePrimitive {
    LinePrimitive {
        r#type: kind as i32,
        pose: None,
        thickness,
        scale_invariant: true,
        points,
        color: Some(c),
        colors: Vec::new(),
        indices: Vec::new(),
    }
}

fn entity(ns: u64, id: &str) -> SceneEntity {
    SceneEntity {
        timestamp: Some(ts(ns)),
        frame_id: "world".to_owned(),
        id: id.to_owned(),
        ..SceneEntity::default()
    }
}

/// The 2σ ellipse of the (x, y) block of `cov` around `x` (36 points, a closed loop).
fn ellipse(x: &Location, cov: &nalgebra::Matrix3<f64>) -> Vec<Point3> {
    let c = cov.fixed_view::<2, 2>(0, 0).into_owned();
    let e = nalgebra::SymmetricEigen::new((c + c.transpose()) * 0.5);
    (0..36)
        .map(|i| {
            let t = f64::from(i) * std::f64::consts::TAU / 36.0;
            let v = e.eigenvectors
                * nalgebra::Vector2::new(
                    2.0 * e.eigenvalues[0].max(0.0).sqrt() * t.cos(),
                    2.0 * e.eigenvalues[1].max(0.0).sqrt() * t.sin(),
                );
            p3(x.x + v[0], x.y + v[1])
        })
        .collect()
}

/// Times (ns) of the dataset's steps.
fn step_times(ds: &Dataset) -> Vec<u64> {
    let origin = ds.manifest.time_origin.unwrap_or(0.0);
    ds.trajectory
        .iter()
        .map(|s| ((origin + s.time).max(0.0) * 1e9).round() as u64)
        .collect()
}

/// The trajectories of one experiment: pose, path, ellipse per step.
fn write_estimates(
    w: &mut Writer,
    name: &str,
    estimates: &[StepEstimate],
    times: &[u64],
    tf: &mut BTreeMap<usize, Vec<FrameTransform>>,
) {
    let pose_ch = w.channel::<PoseInFrame>(&format!("/{name}/pose"));
    let path_ch = w.channel::<PosesInFrame>(&format!("/{name}/path"));
    let ell_ch = w.channel::<SceneUpdate>(&format!("/{name}/ellipse"));
    let s = stride(estimates.len());
    let mut path = Vec::with_capacity(estimates.len());
    for (i, e) in estimates.iter().enumerate() {
        let Some(&ns) = times.get(e.step) else {
            continue;
        };
        tf.entry(e.step).or_default().push(transform(
            ns,
            "world",
            &format!("{name}/robot"),
            &e.estimate,
        ));
        let p = pose(&e.estimate);
        path.push(p);
        w.log(
            &pose_ch,
            &PoseInFrame {
                timestamp: Some(ts(ns)),
                frame_id: "world".into(),
                pose: Some(p),
            },
            ns,
        );
        if i.is_multiple_of(s) || i + 1 == estimates.len() {
            w.log(
                &path_ch,
                &PosesInFrame {
                    timestamp: Some(ts(ns)),
                    frame_id: "world".into(),
                    poses: path.clone(),
                },
                ns,
            );
        }
        let mut el = entity(ns, "ellipse");
        el.lines.push(line(
            line_primitive::Type::LineLoop,
            ellipse(&e.estimate, &e.cov),
            color(1.0, 0.6, 0.0),
            2.0,
        ));
        w.log(
            &ell_ch,
            &SceneUpdate {
                deletions: Vec::new(),
                entities: vec![el],
            },
            ns,
        );
    }
}

/// Writes a run as an MCAP file (atomically: a temporary file, then renamed).
///
/// `laser` is the laser experiment's result with the map snapshots of its run,
/// `monocular` the monocular experiment's; either may be absent.
///
/// # Errors
/// [`ExportError`] when the writer fails or the file cannot be written.
pub fn write_mcap(
    path: &Path,
    ds: &Dataset,
    laser: Option<(&LaserEkfResult, &MapGrowth)>,
    monocular: Option<&MonocularEifResult>,
) -> Result<ExportSummary, ExportError> {
    let werr = |source| ExportError::Writer {
        path: path.display().to_string(),
        source,
    };
    let ctx = Context::new();
    let handle = ctx
        .mcap_writer()
        .create(Cursor::new(Vec::new()))
        .map_err(werr)?;
    let mut w = Writer {
        ctx: ctx.clone(),
        counts: BTreeMap::new(),
    };
    let times = step_times(ds);
    let t0 = times.first().copied().unwrap_or(0);
    let mut tf: BTreeMap<usize, Vec<FrameTransform>> = BTreeMap::new();

    // The a priori map, once.
    if !ds.map.walls.is_empty() || !ds.map.vertical_edges.is_empty() {
        let ch = w.channel::<SceneUpdate>("/map/prior");
        let mut e = entity(t0, "prior");
        let pts = ds
            .map
            .walls
            .iter()
            .flat_map(|wl| [p3(wl.start[0], wl.start[1]), p3(wl.end[0], wl.end[1])])
            .collect();
        e.lines.push(line(
            line_primitive::Type::LineList,
            pts,
            color(0.6, 0.6, 0.6),
            2.0,
        ));
        for v in &ds.map.vertical_edges {
            e.spheres.push(SpherePrimitive {
                pose: Some(pose(&Location::new(v.position[0], v.position[1], 0.0))),
                size: Some(Vector3 {
                    x: 0.08,
                    y: 0.08,
                    z: 0.08,
                }),
                color: Some(color(0.2, 0.4, 1.0)),
            });
        }
        w.log(
            &ch,
            &SceneUpdate {
                deletions: Vec::new(),
                entities: vec![e],
            },
            t0,
        );
    }

    // Truth and odometry, per step.
    let truth_pose = w.channel::<PoseInFrame>("/truth/pose");
    let truth_path = w.channel::<PosesInFrame>("/truth/path");
    let odo_pose = w.channel::<PoseInFrame>("/odometry/pose");
    let odo_path = w.channel::<PosesInFrame>("/odometry/path");
    let s = stride(ds.steps());
    let (mut tp, mut op) = (Vec::new(), Vec::new());
    for (k, (st, &ns)) in ds.trajectory.iter().zip(&times).enumerate() {
        let last = k + 1 == ds.steps();
        let o = pose(&st.odometry);
        op.push(o);
        tf.entry(k)
            .or_default()
            .push(transform(ns, "world", "odometry/robot", &st.odometry));
        w.log(
            &odo_pose,
            &PoseInFrame {
                timestamp: Some(ts(ns)),
                frame_id: "world".into(),
                pose: Some(o),
            },
            ns,
        );
        if k.is_multiple_of(s) || last {
            w.log(
                &odo_path,
                &PosesInFrame {
                    timestamp: Some(ts(ns)),
                    frame_id: "world".into(),
                    poses: op.clone(),
                },
                ns,
            );
        }
        if let Some(t) = &st.truth {
            let p = pose(t);
            tp.push(p);
            tf.entry(k)
                .or_default()
                .push(transform(ns, "world", "truth/robot", t));
            w.log(
                &truth_pose,
                &PoseInFrame {
                    timestamp: Some(ts(ns)),
                    frame_id: "world".into(),
                    pose: Some(p),
                },
                ns,
            );
        }
        if (k.is_multiple_of(s) || last) && !tp.is_empty() {
            w.log(
                &truth_path,
                &PosesInFrame {
                    timestamp: Some(ts(ns)),
                    frame_id: "world".into(),
                    poses: tp.clone(),
                },
                ns,
            );
        }
    }

    if let Some((result, growth)) = laser {
        write_estimates(&mut w, "laser_ekf", &result.estimates, &times, &mut tf);
        if let Some(l) = &ds.manifest.laser {
            tf.entry(0).or_default().push(transform(
                t0,
                "laser_ekf/robot",
                "laser_ekf/laser",
                &l.x_rs,
            ));
            let ch = w.channel::<LaserScan>("/laser_ekf/scan");
            let last = l.first_angle + (l.beams.saturating_sub(1)) as f64 * l.angle_increment;
            for scan in &ds.scans {
                let Some(&ns) = times.get(scan.step) else {
                    continue;
                };
                let ranges = scan
                    .ranges
                    .iter()
                    .map(|&r| if l.is_valid_range(r) { r } else { f64::NAN })
                    .collect();
                w.log(
                    &ch,
                    &LaserScan {
                        timestamp: Some(ts(ns)),
                        frame_id: "laser_ekf/laser".into(),
                        pose: Some(pose(&Location::identity())),
                        start_angle: l.first_angle,
                        end_angle: last,
                        ranges,
                        intensities: scan.intensities.clone().unwrap_or_default(),
                    },
                    ns,
                );
            }
        }
        let ch = w.channel::<SceneUpdate>("/laser_ekf/map");
        for (k, features) in &growth.snapshots {
            let Some(&ns) = times.get(*k) else {
                continue;
            };
            let mut e = entity(ns, "map");
            let mut pts = Vec::new();
            for f in features {
                match f {
                    MapFeature::Segment(a, b) => {
                        pts.push(p3(a[0], a[1]));
                        pts.push(p3(b[0], b[1]));
                    }
                    MapFeature::Point(p) => e.spheres.push(SpherePrimitive {
                        pose: Some(pose(&Location::new(p[0], p[1], 0.0))),
                        size: Some(Vector3 {
                            x: 0.08,
                            y: 0.08,
                            z: 0.08,
                        }),
                        color: Some(color(1.0, 0.2, 0.2)),
                    }),
                }
            }
            e.lines.push(line(
                line_primitive::Type::LineList,
                pts,
                color(1.0, 0.2, 0.2),
                3.0,
            ));
            w.log(
                &ch,
                &SceneUpdate {
                    deletions: Vec::new(),
                    entities: vec![e],
                },
                ns,
            );
        }
    }

    if let Some(result) = monocular {
        write_estimates(&mut w, "monocular_eif", &result.estimates, &times, &mut tf);
        let ch = w.channel::<SceneUpdate>("/monocular_eif/rays");
        for st in &result.steps {
            let Some(&ns) = times.get(st.step) else {
                continue;
            };
            let cam = st.estimate.compose(&st.x_rc);
            let (mut paired, mut other) = (Vec::new(), Vec::new());
            for r in &st.rays {
                let end = cam.compose(&Location::new(
                    10.0 * r.bearing.cos(),
                    10.0 * r.bearing.sin(),
                    0.0,
                ));
                let v = if r.paired_with.is_some() {
                    &mut paired
                } else {
                    &mut other
                };
                v.push(p3(cam.x, cam.y));
                v.push(p3(end.x, end.y));
            }
            let mut e = entity(ns, "rays");
            e.lines.push(line(
                line_primitive::Type::LineList,
                paired,
                color(0.1, 0.8, 0.2),
                1.0,
            ));
            e.lines.push(line(
                line_primitive::Type::LineList,
                other,
                color(0.5, 0.5, 0.5),
                1.0,
            ));
            w.log(
                &ch,
                &SceneUpdate {
                    deletions: Vec::new(),
                    entities: vec![e],
                },
                ns,
            );
        }
    }

    // The transforms, in step order.
    let tf_ch = w.channel::<FrameTransforms>("/tf");
    for (k, transforms) in tf {
        let ns = times.get(k).copied().unwrap_or(t0);
        w.log(&tf_ch, &FrameTransforms { transforms }, ns);
    }

    let bytes = handle.close().map_err(werr)?.into_inner();
    crate::io::write_atomic(path, &bytes)?;
    Ok(ExportSummary {
        messages: w.counts,
        bytes: bytes.len(),
    })
}

/// One channel of a recording read back by [`read_back`].
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ChannelCheck {
    /// Schema name (`foxglove.LaserScan`).
    pub schema: String,
    /// Messages read and decoded.
    pub messages: usize,
}

fn decode_as(schema: &str, data: &[u8]) -> Result<(), String> {
    use prost::Message as _;
    let r = match schema {
        "foxglove.FrameTransforms" => FrameTransforms::decode(data).map(|_| ()),
        "foxglove.LaserScan" => LaserScan::decode(data).map(|_| ()),
        "foxglove.PoseInFrame" => PoseInFrame::decode(data).map(|_| ()),
        "foxglove.PosesInFrame" => PosesInFrame::decode(data).map(|_| ()),
        "foxglove.SceneUpdate" => SceneUpdate::decode(data).map(|_| ()),
        other => return Err(format!("unexpected schema {other}")),
    };
    r.map_err(|e| e.to_string())
}

/// Reads a recording back with the `mcap` crate and checks it: every channel has a protobuf
/// schema (a `FileDescriptorSet` that defines the schema's message), every message is
/// protobuf and decodes as that message; returns the channels by topic.
///
/// # Errors
/// [`ExportError::Read`] naming what does not check.
pub fn read_back(path: &Path) -> Result<BTreeMap<String, ChannelCheck>, ExportError> {
    use prost::Message as _;
    let err = |message: String| ExportError::Read {
        path: path.display().to_string(),
        message,
    };
    let bytes = std::fs::read(path).map_err(|e| err(e.to_string()))?;
    let stream = ::mcap::MessageStream::new(&bytes).map_err(|e| err(e.to_string()))?;
    let mut out: BTreeMap<String, ChannelCheck> = BTreeMap::new();
    let mut schemas_ok: BTreeMap<String, ()> = BTreeMap::new();
    for m in stream {
        let m = m.map_err(|e| err(e.to_string()))?;
        let topic = &m.channel.topic;
        let Some(schema) = &m.channel.schema else {
            return Err(err(format!("channel {topic} has no schema")));
        };
        if schema.encoding != "protobuf" || m.channel.message_encoding != "protobuf" {
            return Err(err(format!(
                "channel {topic}: schema encoding {:?}, message encoding {:?} (protobuf expected)",
                schema.encoding, m.channel.message_encoding
            )));
        }
        if !schemas_ok.contains_key(&schema.name) {
            let fds = prost_types::FileDescriptorSet::decode(&schema.data[..])
                .map_err(|e| err(format!("schema {}: {e}", schema.name)))?;
            let defined = fds.file.iter().any(|f| {
                f.message_type
                    .iter()
                    .any(|d| format!("{}.{}", f.package(), d.name()) == schema.name)
            });
            if !defined {
                return Err(err(format!(
                    "schema {} is not defined by its FileDescriptorSet",
                    schema.name
                )));
            }
            schemas_ok.insert(schema.name.clone(), ());
        }
        decode_as(&schema.name, &m.data)
            .map_err(|e| err(format!("channel {topic} message {}: {e}", m.sequence)))?;
        let c = out.entry(topic.clone()).or_insert_with(|| ChannelCheck {
            schema: schema.name.clone(),
            messages: 0,
        });
        c.messages += 1;
    }
    Ok(out)
}
