//! `cps import carmen|mrclam`: real public logs → the dataset format (`cps-dataset`).
//!
//! * `carmen`: a CARMEN log (plain or gzip; raw or corrected) through
//!   [`cps_dataset::import_carmen`]; the reference (true) locations come from a join table
//!   (`--reference`, e.g. `csail-reference-poses.txt`), a corrected log of the same run
//!   (`--corrected`), the log's own poses (`--log-is-corrected`), or nowhere.
//! * `ros2`: a ROS 2 bag (rosbag2 folder or `.mcap`) through
//!   [`cps_dataset::ros2::import_ros2`]; `--list` prints its topics (docs/ros2.md).
//! * `mrclam`: one robot of a UTIAS MRCLAM dataset directory through
//!   [`cps_dataset::import_mrclam`].
//!
//! The dataset is written into `--out` only after the whole import succeeded, with the
//! importer's counts in `OUT/import.json` (documented in `docs/outputs.md`).

use std::path::{Path, PathBuf};
use std::time::Instant;

use cps_dataset::{CarmenImportOptions, CarmenReference, Dataset, MrclamOptions};
use serde::Serialize;

use super::{check_dir, check_file, input_from, table};
use crate::cli::CliError;

/// Options of `cps import`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The log format.
    #[command(subcommand)]
    pub source: ImportSource,
}

/// The importers.
#[derive(Debug, clap::Subcommand)]
pub enum ImportSource {
    /// Import a CARMEN log (FLASER / ROBOTLASER1 scans with odometry).
    #[command(
        after_help = "Writes the dataset (manifest.json, trajectory.csv, laser.jsonl, \
                            map.json) and OUT/import.json with the importer's counts."
    )]
    Carmen(CarmenArgs),
    /// Import one robot of a UTIAS MRCLAM dataset (odometry, range–bearing, Vicon truth).
    #[command(
        after_help = "Writes the dataset (manifest.json, trajectory.csv, landmarks.csv, \
                            map.json) and OUT/import.json with the importer's counts."
    )]
    Mrclam(MrclamArgs),
    /// Import a ROS 2 bag (`LaserScan`, `Odometry`, tf; optional ground truth); see docs/ros2.md.
    #[command(
        after_help = "Writes the dataset (manifest.json, trajectory.csv, laser.jsonl, \
                            map.json) and OUT/import.json with the importer's counts. \
                            With --list, prints the bag's topics and writes nothing."
    )]
    Ros2(Ros2Args),
}

/// Options of `cps import ros2`.
#[derive(Debug, clap::Args)]
pub struct Ros2Args {
    /// The bag: a rosbag2 folder (with metadata.yaml) or one .mcap file (.db3 with the
    /// `sqlite` feature).
    #[arg(long, value_name = "PATH")]
    pub bag: PathBuf,
    /// Print the bag's topics, types, message counts and rates; import nothing.
    #[arg(long)]
    pub list: bool,
    /// Topic of the `sensor_msgs/msg/LaserScan` messages.
    #[arg(long, value_name = "TOPIC", default_value = "/scan")]
    pub scan_topic: String,
    /// Topic of the `nav_msgs/msg/Odometry` messages.
    #[arg(long, value_name = "TOPIC", default_value = "/odom")]
    pub odom_topic: String,
    /// Ground-truth topic (`nav_msgs/msg/Odometry`, `geometry_msgs/msg/PoseStamped` or
    /// `PoseWithCovarianceStamped`).
    #[arg(long, value_name = "TOPIC")]
    pub truth_topic: Option<String>,
    /// The robot frame (default: the odometry's `child_frame_id`, e.g. `base_link`).
    #[arg(long, value_name = "FRAME")]
    pub base_frame: Option<String>,
    /// Minimum valid range (m); the larger of this and the scans' `range_min` is used.
    #[arg(long, value_name = "M")]
    pub min_range: Option<f64>,
    /// Maximum valid range (m, exclusive); the smaller of this and the scans' `range_max` is
    /// used.
    #[arg(long, value_name = "M")]
    pub max_range: Option<f64>,
    /// Largest spacing (s) of the odometry messages a scan's pose is interpolated between.
    #[arg(long, value_name = "S", default_value_t = 0.5)]
    pub max_odometry_gap: f64,
    /// Largest spacing (s) of the truth messages a true pose is interpolated between.
    #[arg(long, value_name = "S", default_value_t = 0.1)]
    pub max_truth_gap: f64,
    /// Dataset name (default: the bag's name up to its first dot).
    #[arg(long)]
    pub name: Option<String>,
    /// Import at most N scans.
    #[arg(long, value_name = "N")]
    pub max_scans: Option<usize>,
    /// Output dataset directory.
    #[arg(long, value_name = "DIR", required_unless_present = "list")]
    pub out: Option<PathBuf>,
}

/// Options of `cps import carmen`.
#[derive(Debug, clap::Args)]
pub struct CarmenArgs {
    /// The CARMEN log (plain or .gz), raw or corrected.
    #[arg(long, value_name = "FILE")]
    pub log: PathBuf,
    /// Join table `raw_scan_index logger_t ipc_t x y θ` giving reference poses of some scans
    /// (e.g. csail-reference-poses.txt).
    #[arg(long, value_name = "FILE", conflicts_with_all = ["corrected", "log_is_corrected"])]
    pub reference: Option<PathBuf>,
    /// A corrected log of the same run: its scans lend their poses to the matching raw scans.
    #[arg(long, value_name = "FILE", conflicts_with = "log_is_corrected")]
    pub corrected: Option<PathBuf>,
    /// The log itself is corrected: its poses are the reference.
    #[arg(long)]
    pub log_is_corrected: bool,
    /// Dataset name (default: the log's file name up to its first dot).
    #[arg(long)]
    pub name: Option<String>,
    /// Keep only the scans that have a reference pose.
    #[arg(long)]
    pub only_reference: bool,
    /// Import at most N scans.
    #[arg(long, value_name = "N")]
    pub max_scans: Option<usize>,
    /// Output dataset directory.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
}

/// Options of `cps import mrclam`.
#[derive(Debug, clap::Args)]
pub struct MrclamArgs {
    /// The MRCLAM dataset directory (`Robot<n>_Odometry.dat`, `Robot<n>_Measurement.dat`,
    /// `Robot<n>_Groundtruth.dat`, `Landmark_Groundtruth.dat`, `Barcodes.dat`).
    #[arg(long, value_name = "DIR")]
    pub dir: PathBuf,
    /// Robot number (1–5).
    #[arg(long, value_name = "N", default_value_t = 3)]
    pub robot: u32,
    /// Start of the imported window, seconds after the first ground-truth sample.
    #[arg(long, value_name = "S", default_value_t = 0.0)]
    pub start: f64,
    /// Length of the window (s); default: to the end of the data.
    #[arg(long, value_name = "D")]
    pub duration: Option<f64>,
    /// Output dataset directory.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
}

/// `OUT/import.json`.
#[derive(Debug, Serialize)]
struct ImportOut<S: Serialize> {
    format: &'static str,
    importer: &'static str,
    input: String,
    reference: Option<String>,
    steps: usize,
    steps_with_truth: usize,
    stats: S,
}

fn write_dataset<S: Serialize>(
    ds: &Dataset,
    out: &Path,
    record: &ImportOut<S>,
) -> Result<(), CliError> {
    ds.write(out)
        .map_err(|e| CliError::Failure(crate::cli::one_line(&e)))?;
    crate::io::write_json(&out.join("import.json"), record)?;
    Ok(())
}

fn carmen(a: &CarmenArgs) -> Result<(), CliError> {
    let t0 = Instant::now();
    check_file(&a.log)?;
    let reference = if let Some(p) = &a.reference {
        check_file(p)?;
        CarmenReference::JoinTable(p.clone())
    } else if let Some(p) = &a.corrected {
        check_file(p)?;
        CarmenReference::CorrectedLog(p.clone())
    } else if a.log_is_corrected {
        CarmenReference::LogPoses
    } else {
        CarmenReference::None
    };
    let options = CarmenImportOptions {
        name: a.name.clone().unwrap_or_default(),
        only_reference_steps: a.only_reference,
        max_scans: a.max_scans,
        ..CarmenImportOptions::default()
    };
    let (ds, stats) = cps_dataset::import_carmen(&a.log, &reference, &options)
        .map_err(|e| input_from(&a.log, &e))?;
    let with_truth = ds.trajectory.iter().filter(|s| s.truth.is_some()).count();
    let record = ImportOut {
        format: "cps-import/1",
        importer: "carmen",
        input: a.log.display().to_string(),
        reference: a
            .reference
            .as_ref()
            .or(a.corrected.as_ref())
            .map(|p| p.display().to_string()),
        steps: ds.steps(),
        steps_with_truth: with_truth,
        stats: stats.clone(),
    };
    write_dataset(&ds, &a.out, &record)?;
    let rows = vec![
        vec!["scans in log".into(), stats.scans_in_log.to_string()],
        vec!["steps written".into(), stats.steps.to_string()],
        vec![
            "with reference".into(),
            stats.steps_with_reference.to_string(),
        ],
        vec![
            "unmatched references".into(),
            stats.unmatched_references.to_string(),
        ],
        vec![
            "RAWLASER skipped".into(),
            stats.raw_laser_skipped.to_string(),
        ],
        vec![
            "other laser skipped".into(),
            (stats.other_laser_skipped + stats.inconsistent_scans_skipped).to_string(),
        ],
        vec!["times held".into(), stats.times_held.to_string()],
    ];
    print!("{}", table(&["import carmen", "count"], &rows));
    println!(
        "wrote dataset {} in {:.2} s",
        a.out.display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}

fn mrclam(a: &MrclamArgs) -> Result<(), CliError> {
    let t0 = Instant::now();
    check_dir(&a.dir)?;
    if !(1..=5).contains(&a.robot) {
        return Err(CliError::Input(format!(
            "cps import mrclam: --robot {}: must be 1 to 5",
            a.robot
        )));
    }
    // the importer's files, plain or gzip: each must be there and not empty
    let robot = format!("Robot{}", a.robot);
    for name in [
        "Barcodes.dat".to_owned(),
        "Landmark_Groundtruth.dat".to_owned(),
        format!("{robot}_Odometry.dat"),
        format!("{robot}_Measurement.dat"),
        format!("{robot}_Groundtruth.dat"),
    ] {
        let plain = a.dir.join(&name);
        let gz = a.dir.join(format!("{name}.gz"));
        if plain.exists() || !gz.exists() {
            check_file(&plain)?;
        } else {
            check_file(&gz)?;
        }
    }
    let options = MrclamOptions {
        robot: a.robot,
        start: a.start,
        duration: a.duration,
        ..MrclamOptions::default()
    };
    let (ds, stats) =
        cps_dataset::import_mrclam(&a.dir, &options).map_err(|e| input_from(&a.dir, &e))?;
    let with_truth = ds.trajectory.iter().filter(|s| s.truth.is_some()).count();
    let record = ImportOut {
        format: "cps-import/1",
        importer: "mrclam",
        input: a.dir.display().to_string(),
        reference: None,
        steps: ds.steps(),
        steps_with_truth: with_truth,
        stats: stats.clone(),
    };
    write_dataset(&ds, &a.out, &record)?;
    let rows = vec![
        vec!["steps".into(), ds.steps().to_string()],
        vec!["steps with truth".into(), with_truth.to_string()],
        vec![
            "landmarks in map".into(),
            ds.map.vertical_edges.len().to_string(),
        ],
        vec![
            "measurements kept".into(),
            stats.landmark_measurements.to_string(),
        ],
        vec![
            "robot sightings dropped".into(),
            stats.robot_measurements.to_string(),
        ],
        vec![
            "unknown barcodes".into(),
            stats.unknown_barcodes.to_string(),
        ],
        vec![
            "out-of-order rows".into(),
            stats.out_of_order_rows.to_string(),
        ],
    ];
    print!("{}", table(&["import mrclam", "count"], &rows));
    println!(
        "wrote dataset {} in {:.2} s",
        a.out.display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}

fn ros2(a: &Ros2Args) -> Result<(), CliError> {
    let t0 = Instant::now();
    if !a.bag.exists() {
        return Err(CliError::Input(format!(
            "{}: no such bag (folder or file)",
            a.bag.display()
        )));
    }
    if a.bag.is_file() {
        check_file(&a.bag)?;
    }
    if a.list {
        let topics = cps_dataset::ros2::list_topics(&a.bag).map_err(|e| input_from(&a.bag, &e))?;
        let rows: Vec<Vec<String>> = topics
            .iter()
            .map(|t| {
                vec![
                    t.topic.clone(),
                    t.type_name.clone(),
                    t.count.to_string(),
                    format!("{:.2}", t.rate()),
                ]
            })
            .collect();
        print!(
            "{}",
            table(&["topic", "type", "messages", "rate Hz"], &rows)
        );
        return Ok(());
    }
    let Some(out) = &a.out else {
        return Err(CliError::Input(
            "cps import ros2: --out DIR is required (or --list)".into(),
        ));
    };
    let options = cps_dataset::ros2::Ros2ImportOptions {
        name: a.name.clone().unwrap_or_default(),
        scan_topic: a.scan_topic.clone(),
        odom_topic: a.odom_topic.clone(),
        truth_topic: a.truth_topic.clone(),
        base_frame: a.base_frame.clone(),
        min_range: a.min_range,
        max_range: a.max_range,
        max_odometry_gap: a.max_odometry_gap,
        max_truth_gap: a.max_truth_gap,
        max_scans: a.max_scans,
        ..cps_dataset::ros2::Ros2ImportOptions::default()
    };
    let (ds, stats) =
        cps_dataset::ros2::import_ros2(&a.bag, &options).map_err(|e| input_from(&a.bag, &e))?;
    let record = ImportOut {
        format: "cps-import/1",
        importer: "ros2",
        input: a.bag.display().to_string(),
        reference: a.truth_topic.clone(),
        steps: ds.steps(),
        steps_with_truth: stats.steps_with_truth,
        stats: stats.clone(),
    };
    write_dataset(&ds, out, &record)?;
    let rows = vec![
        vec!["messages in bag".into(), stats.messages.to_string()],
        vec!["scans in bag".into(), stats.scans_in_bag.to_string()],
        vec!["steps written".into(), stats.steps.to_string()],
        vec!["with truth".into(), stats.steps_with_truth.to_string()],
        vec![
            "scans without odometry".into(),
            stats.scans_without_odometry.to_string(),
        ],
        vec![
            "other laser skipped".into(),
            stats.inconsistent_scans_skipped.to_string(),
        ],
        vec![
            "readings no return".into(),
            stats.readings_dropped.to_string(),
        ],
    ];
    print!("{}", table(&["import ros2", "count"], &rows));
    println!(
        "robot frame {}, laser frame {}; odometry noise: {}",
        stats.frames.0,
        stats.frames.1,
        stats
            .odometry_noise
            .as_deref()
            .unwrap_or("not in the bag (covariances zero)")
    );
    if !stats.ignored_topics.is_empty() {
        println!("ignored topics: {}", stats.ignored_topics.join(", "));
    }
    println!(
        "wrote dataset {} in {:.2} s",
        out.display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}

/// Runs `cps import`.
///
/// # Errors
/// [`CliError::Input`] (exit status 2) for missing or malformed input files;
/// [`CliError::Failure`] when the dataset cannot be written.
pub fn run(args: &Args) -> Result<(), CliError> {
    match &args.source {
        ImportSource::Carmen(a) => carmen(a),
        ImportSource::Mrclam(a) => mrclam(a),
        ImportSource::Ros2(a) => ros2(a),
    }
}
