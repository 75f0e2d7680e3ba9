//! Import speed of the ROS 2 bag importer: the 200-scan MIT CSAIL bag of `data/ros2/`, and
//! the whole log's bag (1988 scans) when the shared data folder is there (`CPS_SHARED`, or
//! `../shared` next to the repository).

#![allow(clippy::expect_used, missing_docs)]

use std::path::{Path, PathBuf};

use cps_dataset::ros2::{Ros2ImportOptions, import_ros2};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};

fn bench(c: &mut Criterion) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let shared =
        std::env::var_os("CPS_SHARED").map_or_else(|| root.join("../shared"), PathBuf::from);
    let mut g = c.benchmark_group("ros2_import");
    g.sample_size(20);
    for (name, bag) in [
        (
            "mit-csail-first200",
            root.join("data/ros2/mit-csail-first200-mcap"),
        ),
        ("mit-csail-full", shared.join("data/ros2/mit-csail-mcap")),
    ] {
        if !bag.exists() {
            continue;
        }
        let o = Ros2ImportOptions::default();
        let (ds, _) = import_ros2(&bag, &o).expect("bag imports");
        g.throughput(Throughput::Elements(ds.scans.len() as u64));
        g.bench_function(name, |b| {
            b.iter(|| import_ros2(&bag, &o).expect("bag imports"))
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
