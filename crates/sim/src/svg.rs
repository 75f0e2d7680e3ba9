//! A picture of the map and the trajectories as SVG text (written by hand: a plan of lines
//! and dots needs no plotting library, and the text stays byte-for-byte deterministic).

use std::fmt::Write as _;

use crate::experiment::Experiment;
use crate::scenario::Surface;
use crate::world::{CornerShape, EdgeKind};

/// Which trajectories to draw.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SvgOptions {
    /// The nominal trajectory (grey, dotted).
    pub nominal: bool,
    /// The odometric trajectory (red, dashed).
    pub odometry: bool,
    /// The true trajectory (blue).
    pub truth: bool,
    /// Pixels per metre.
    pub scale: f64,
}

impl Default for SvgOptions {
    fn default() -> Self {
        Self {
            nominal: true,
            odometry: true,
            truth: true,
            scale: 50.0,
        }
    }
}

/// The map (walls by material, vertical edges by kind) and the trajectories, as an SVG
/// document. y grows upwards in the world and downwards in SVG, so y is flipped.
pub fn map_svg(exp: &Experiment, opt: &SvgOptions) -> String {
    let b = exp.world.bounds;
    let mut pts: Vec<(f64, f64)> = Vec::new();
    for s in &exp.trajectory.steps {
        if opt.odometry {
            pts.push((s.odometry.x, s.odometry.y));
        }
        pts.push((s.truth.x, s.truth.y));
    }
    let (mut x0, mut y0, mut x1, mut y1) = (b[0], b[1], b[2], b[3]);
    for (x, y) in pts {
        x0 = x0.min(x);
        y0 = y0.min(y);
        x1 = x1.max(x);
        y1 = y1.max(y);
    }
    let m = 0.5;
    let (x0, y0, x1, y1) = (x0 - m, y0 - m, x1 + m, y1 + m);
    let k = opt.scale;
    let (w, h) = ((x1 - x0) * k, (y1 - y0) * k + 30.0);
    let tx = |x: f64| (x - x0) * k;
    let ty = |y: f64| (y1 - y) * k;
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w:.0}" height="{h:.0}" viewBox="0 0 {w:.1} {h:.1}" font-family="sans-serif" font-size="12">"#
    );
    let _ = writeln!(s, r#"<rect width="100%" height="100%" fill="white"/>"#);
    for wall in &exp.map.walls {
        let (color, width) = match wall.surface {
            Surface::Wall => ("#222", 2.0),
            Surface::Door => ("#a0522d", 4.0),
            Surface::Column => ("#555", 2.0),
        };
        let _ = writeln!(
            s,
            r#"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="{color}" stroke-width="{width}"/>"#,
            tx(wall.start.x),
            ty(wall.start.y),
            tx(wall.end.x),
            ty(wall.end.y)
        );
    }
    for e in &exp.map.edges {
        let color = match (e.kind, e.shape) {
            (EdgeKind::DoorFrame, _) => "#d2691e",
            (_, CornerShape::Convex) => "#2e8b57",
            _ => "#4169e1",
        };
        let _ = writeln!(
            s,
            r#"<circle cx="{:.1}" cy="{:.1}" r="3" fill="{color}"/>"#,
            tx(e.measured.x),
            ty(e.measured.y)
        );
    }
    let poly = |s: &mut String, pts: Vec<(f64, f64)>, style: &str| {
        let mut d = String::new();
        for (i, (x, y)) in pts.iter().enumerate() {
            let _ = write!(
                d,
                "{}{:.1},{:.1}",
                if i == 0 { "M" } else { " L" },
                tx(*x),
                ty(*y)
            );
        }
        let _ = writeln!(s, r#"<path d="{d}" fill="none" {style}/>"#);
    };
    let st = &exp.trajectory.steps;
    if opt.nominal {
        poly(
            &mut s,
            st.iter().map(|p| (p.nominal.x, p.nominal.y)).collect(),
            r##"stroke="#999" stroke-width="1.5" stroke-dasharray="2,3""##,
        );
    }
    if opt.odometry {
        poly(
            &mut s,
            st.iter().map(|p| (p.odometry.x, p.odometry.y)).collect(),
            r##"stroke="#d62728" stroke-width="1.5" stroke-dasharray="6,3""##,
        );
    }
    if opt.truth {
        poly(
            &mut s,
            st.iter().map(|p| (p.truth.x, p.truth.y)).collect(),
            r##"stroke="#1f77b4" stroke-width="2""##,
        );
        for p in st {
            let _ = writeln!(
                s,
                r##"<circle cx="{:.1}" cy="{:.1}" r="1.8" fill="#1f77b4"/>"##,
                tx(p.truth.x),
                ty(p.truth.y)
            );
        }
    }
    let (corners, doors) = exp.world.edge_counts();
    let _ = writeln!(
        s,
        r##"<text x="6" y="{:.0}">{}: {} walls, {} corners (blue concave, green convex), {} door frames (orange); {} steps — true (blue), odometry (red dashed), nominal (grey dotted)</text>"##,
        h - 10.0,
        exp.scenario.name,
        exp.world.walls.len(),
        corners,
        doors,
        st.len()
    );
    s.push_str("</svg>\n");
    s
}
