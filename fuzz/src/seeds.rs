//! Seed inputs per target, built from the small real data in `data/` (and what the
//! importers make of it). `run.sh` writes them into `fuzz/corpus/<target>/` before a run
//! (`cps-fuzz seeds <target> <dir>`), so no corpus needs to be committed.

use std::io::Cursor;
use std::path::{Path, PathBuf};

use crate::targets::{DATASET_FILES, MRCLAM_FILES};
use crate::{DATA, MAX_INPUT, head_lines, join_sections, read_maybe_gz, scratch};

/// The seeds of target `name` (empty for an unknown name).
pub fn seeds(name: &str) -> Vec<Vec<u8>> {
    let data = Path::new(DATA);
    let mut out = match name {
        "carmen" => carmen(data),
        "mrclam" => mrclam(data),
        "dataset_manifest" => dataset_file(0),
        "dataset_map" => dataset_file(1),
        "dataset_trajectory" => dataset_file(2),
        "dataset_records" => {
            // selector byte 0 = laser.jsonl, 1 = landmarks.csv, 2 = images.csv
            let mut v: Vec<Vec<u8>> = dataset_file(3)
                .into_iter()
                .map(|s| [&[0u8][..], &head_lines(&s, 20)].concat())
                .collect();
            v.extend(
                dataset_file(4)
                    .into_iter()
                    .map(|s| [&[1u8][..], &s].concat()),
            );
            v.push(
                [
                    &[2u8][..],
                    format!("{}\n0,left,images/left/000000.png\n3,right,r.png\n", {
                        cps_dataset::IMAGES_HEADER
                    })
                    .as_bytes(),
                ]
                .concat(),
            );
            v
        }
        "dataset_dir" => datasets().iter().map(|p| join_sections(p)).collect(),
        "willson" => willson(data),
        "image_edges" => images(false),
        "chessboard" => images(true),
        _ => Vec::new(),
    };
    for s in &mut out {
        s.truncate(MAX_INPUT);
    }
    out.retain(|s| !s.is_empty());
    out
}

fn carmen(data: &Path) -> Vec<Vec<u8>> {
    [
        ("carmen/mit-csail-first200.clf.gz", 40),
        ("carmen/csail-corrected-first30.log.gz", 20),
        ("laser/intel-corrected-first200.log.gz", 20),
        ("laser/mit-csail-first300.clf.gz", 30),
    ]
    .iter()
    .map(|(f, n)| head_lines(&read_maybe_gz(&data.join(f)), *n))
    .collect()
}

fn mrclam(data: &Path) -> Vec<Vec<u8>> {
    let dir = data.join("mrclam");
    let file = |f: &str| {
        let p = dir.join(f);
        if p.exists() {
            read_maybe_gz(&p)
        } else {
            read_maybe_gz(&dir.join(format!("{f}.gz")))
        }
    };
    let full: Vec<Vec<u8>> = MRCLAM_FILES.iter().map(|f| file(f)).collect();
    // The MRCLAM files start with a few comment lines, then rows at up to ~100 Hz: the
    // first 120 / 40 lines are a second or so of each stream (short inputs keep the
    // importer's executions fast; the 20-s window of the target is never the limit).
    [120, 40]
        .iter()
        .map(|&n| {
            let parts: Vec<Vec<u8>> = full.iter().map(|b| head_lines(b, n)).collect();
            join_sections(&parts)
        })
        .collect()
}

/// The six files of small datasets made by the importers from `data/` (MRCLAM 10 s cut to
/// 30 steps; CARMEN 5 scans).
fn datasets() -> Vec<Vec<Vec<u8>>> {
    let data = Path::new(DATA);
    let mut sets = Vec::new();
    let opts = cps_dataset::MrclamOptions {
        duration: Some(10.0),
        ..Default::default()
    };
    if let Ok((mut ds, _)) = cps_dataset::import_mrclam(&data.join("mrclam"), &opts) {
        ds.trajectory.truncate(30);
        let k = ds.trajectory.len();
        ds.manifest.steps = k;
        ds.landmarks.retain(|m| m.step < k);
        sets.extend(dataset_files(&ds));
    }
    let copts = cps_dataset::CarmenImportOptions {
        max_scans: Some(5),
        ..Default::default()
    };
    if let Ok((ds, _)) = cps_dataset::import_carmen(
        &data.join("carmen/mit-csail-first200.clf.gz"),
        &cps_dataset::CarmenReference::LogPoses,
        &copts,
    ) {
        sets.extend(dataset_files(&ds));
    }
    sets
}

fn dataset_file(i: usize) -> Vec<Vec<u8>> {
    datasets()
        .into_iter()
        .filter_map(|files| files.into_iter().nth(i))
        .filter(|f| !f.is_empty())
        .collect()
}

fn dataset_files(ds: &cps_dataset::Dataset) -> Option<Vec<Vec<u8>>> {
    let dir = scratch("seed");
    let _ = std::fs::remove_dir_all(&dir);
    ds.write(&dir).ok()?;
    Some(
        DATASET_FILES
            .iter()
            .map(|f| std::fs::read(dir.join(f)).unwrap_or_default())
            .collect(),
    )
}

fn willson(data: &Path) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    let tsai = data.join("calibration/tsai");
    for d in ["cc_default", "ncc_default"] {
        if let Ok(rd) = std::fs::read_dir(tsai.join("willson-generated").join(d)) {
            let mut names: Vec<PathBuf> = rd.flatten().map(|e| e.path()).collect();
            names.sort();
            for p in names {
                out.push(head_lines(&std::fs::read(&p).unwrap_or_default(), 60));
            }
        }
    }
    out.push(std::fs::read(tsai.join("willson-v3.0b3/encccpcc.dat")).unwrap_or_default());
    out
}

/// Small images: for `chessboard`, a rendered 5 × 4 board and three OpenCV 9 × 6 sample
/// boards at half size; for `image_edges`, the three indoor/facade photographs scaled to
/// 160 × 120 and the rendered board; each as PNG, JPEG, PNM and TIFF (grey), plus the
/// colour PNG of the first.
fn images(chess: bool) -> Vec<Vec<u8>> {
    use image::{DynamicImage, GrayImage, ImageFormat, Luma};
    let data = Path::new(DATA);
    let board = GrayImage::from_fn(140, 130, |x, y| {
        let (i, j) = ((x as i32 - 10) / 20, (y as i32 - 20) / 20);
        let inside = (10..130).contains(&x) && (20..120).contains(&y);
        Luma([if inside && (i + j) % 2 == 0 { 30 } else { 220 }])
    });
    let mut imgs = vec![DynamicImage::ImageLuma8(board)];
    let files: Vec<&str> = if chess {
        vec![
            "calibration/opencv-chessboard/left01.jpg",
            "calibration/opencv-chessboard/left04.jpg",
            "calibration/opencv-chessboard/left12.jpg",
        ]
    } else {
        vec![
            "images/york_P1020829_indoor.jpg",
            "images/hypersim_ai_001_001_indoor.jpg",
            "images/deeplsd_example_facades.jpg",
        ]
    };
    for f in files {
        if let Ok(img) = image::open(data.join(f)) {
            let (w, h) = if chess { (320, 240) } else { (160, 120) };
            imgs.push(img.resize(w, h, image::imageops::FilterType::Triangle));
        }
    }
    let mut out = Vec::new();
    for (k, img) in imgs.iter().enumerate() {
        let grey = DynamicImage::ImageLuma8(img.to_luma8());
        for fmt in [
            ImageFormat::Png,
            ImageFormat::Jpeg,
            ImageFormat::Pnm,
            ImageFormat::Tiff,
        ] {
            let mut buf = Cursor::new(Vec::new());
            if grey.write_to(&mut buf, fmt).is_ok() {
                out.push(buf.into_inner());
            }
        }
        if k == 1 {
            let mut buf = Cursor::new(Vec::new());
            if DynamicImage::ImageRgb8(img.to_rgb8())
                .write_to(&mut buf, ImageFormat::Png)
                .is_ok()
            {
                out.push(buf.into_inner());
            }
        }
    }
    out
}
