//! Helpers shared by the integration tests.
#![allow(dead_code, clippy::unwrap_used)]

use cps_sim::Scenario;

/// The lab with small images (128 × 128, same field of view) and the first `legs`
/// waypoints: cheap enough to render in a test.
pub fn small_lab(legs: usize) -> Scenario {
    let mut sc = Scenario::cps_lab().unwrap();
    sc.trajectory.waypoints.truncate(legs);
    let rig = sc.cameras.as_mut().unwrap();
    for k in std::iter::once(&mut rig.intrinsics)
        .chain(rig.cameras.iter_mut().filter_map(|c| c.intrinsics.as_mut()))
    {
        let s = f64::from(k.width) / 128.0;
        k.width = 128;
        k.height = 128;
        k.dx *= s;
        k.dy *= s;
        k.cx = (k.cx + 0.5) / s - 0.5;
        k.cy = (k.cy + 0.5) / s - 0.5;
    }
    sc
}
