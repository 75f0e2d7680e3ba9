//! A seeded synthetic test set with exact truth for the segmentation: rooms with closed and
//! open doors, boxes and pillars, isolated spurious short returns (several on one wall),
//! mixed pixels at range discontinuities, and scanners whose "no return" code is their
//! maximum range (a SICK LMS-200 class scanner, 361 beams at 0.5°, and an 8 m scanner whose
//! no-return code is 8.000 m, at 1° and 0.5°).
//!
//! Each scan comes with the truth the evaluation ([`crate::evaluation`]) needs, in the robot
//! frame: every surface as a segment with its kind, what each beam saw (a surface, nothing,
//! a spurious return, a mixed pixel), the corners with their two surfaces and the door jambs
//! with the wall piece that ends there.
//!
//! The world and the beams are ray-cast exactly ([`crate::synthetic::World`]); ranges get
//! N(0, σᵣ²) noise and bearings N(0, σθ²) pointing jitter (σᵣ = 1 cm, σθ = 0.0005 rad).
//! A mixed pixel is the beam just past a range discontinuity (≥ 0.2 m) returning a range
//! between the near and the far surface (uniform in the middle 60 %), as the beam's
//! footprint straddles the edge (Adams & Probert 1996; Tuley et al. 2005). A spurious return
//! is a beam returning a short range (0.1 m up to 70 % of its true range), e.g. dust.
//!
//! Seeds are independent: [`TestSetOptions::tune_seeds`] are the ones the segmentation's
//! defaults may be tuned on, [`TestSetOptions::check_seeds`] the held-out ones.

use cps_spmodel::Location;
use nalgebra::Vector2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::scan::{NoiseModel, Scan};
use crate::synthetic::World;

/// What a surface is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum SurfaceKind {
    /// A room wall (or a piece of it beside a door).
    Wall,
    /// A closed door's leaf, set back 3 cm in its frame.
    Leaf,
    /// The side of a door opening (a jamb, 3 or 10 cm deep).
    Jamb,
    /// The far wall of the corridor seen through an open door.
    Corridor,
    /// A face of a box (0.4–0.8 m).
    Box,
    /// A face of a square pillar (0.3 m).
    Pillar,
}

/// A surface in the robot frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Surface {
    /// Endpoints in the robot frame (m).
    pub a: Vector2<f64>,
    /// Second endpoint (m).
    pub b: Vector2<f64>,
    /// Kind.
    pub kind: SurfaceKind,
}

impl Surface {
    /// The surface's line `x cos α + y sin α = ρ`, ρ ≥ 0, in the robot frame.
    pub fn line(&self) -> (f64, f64) {
        let d = (self.b - self.a).normalize();
        let n = Vector2::new(-d.y, d.x);
        let rho = n.dot(&self.a);
        let (rho, n) = if rho < 0.0 { (-rho, -n) } else { (rho, n) };
        (rho, n.y.atan2(n.x))
    }
}

/// What one beam saw.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum BeamTruth {
    /// A return from this surface (index into [`TruthScan::surfaces`]).
    Surface(usize),
    /// Nothing within the maximum range: the reading is the no-return code.
    NoReturn,
    /// A spurious short return in front of this surface (its true surface).
    Spurious(usize),
    /// A mixed pixel between the near and the far surface at an edge (the far surface).
    Mixed(usize),
}

impl BeamTruth {
    /// The surface the beam's ray really hits (None for no return).
    pub fn surface(&self) -> Option<usize> {
        match *self {
            BeamTruth::Surface(i) | BeamTruth::Spurious(i) | BeamTruth::Mixed(i) => Some(i),
            BeamTruth::NoReturn => None,
        }
    }
}

/// A true corner: where two surfaces meet, in the robot frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TruthCorner {
    /// Position (m).
    pub position: Vector2<f64>,
    /// The two surfaces (indices into [`TruthScan::surfaces`]).
    pub surfaces: [usize; 2],
}

/// A true door jamb (the vertical edge of a door opening in its wall), robot frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TruthJamb {
    /// Position (m), in the wall's plane.
    pub position: Vector2<f64>,
    /// The wall piece that ends there.
    pub wall: usize,
}

/// The scanner of a scan.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Scanner {
    /// SICK LMS-200 class: 361 beams at 0.5°, maximum range 30 m (no-return code 30.0).
    Sick,
    /// An 8 m scanner, 181 beams at 1°, no-return code 8.000.
    Short8mCoarse,
    /// An 8 m scanner, 361 beams at 0.5°, no-return code 8.000.
    Short8mFine,
}

impl Scanner {
    /// (beams, increment in rad, maximum range in m).
    pub fn geometry(&self) -> (usize, f64, f64) {
        match self {
            Scanner::Sick => (361, 0.5f64.to_radians(), 30.0),
            Scanner::Short8mCoarse => (181, 1f64.to_radians(), 8.0),
            Scanner::Short8mFine => (361, 0.5f64.to_radians(), 8.0),
        }
    }

    /// The scan template: beams over the front half-plane, the sensor at the robot origin,
    /// range limits `[0.02, max)`, σᵣ = 1 cm, σθ = 0.0005 rad.
    pub fn template(&self) -> Scan {
        let (n, inc, max) = self.geometry();
        Scan::uniform(-std::f64::consts::FRAC_PI_2, inc, vec![0.0; n])
            .with_range_limits(0.02, max)
            .with_noise(NoiseModel::default())
    }
}

/// One scan with its exact truth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TruthScan {
    /// Seed it came from.
    pub seed: u64,
    /// Index within the seed.
    pub index: usize,
    /// The scanner.
    pub scanner: Scanner,
    /// The noisy scan (no-return readings hold the code = the maximum range).
    pub scan: Scan,
    /// What each beam saw.
    pub beams: Vec<BeamTruth>,
    /// Every surface, robot frame.
    pub surfaces: Vec<Surface>,
    /// Corners (room, box and pillar corners), robot frame.
    pub corners: Vec<TruthCorner>,
    /// Door jambs, robot frame.
    pub jambs: Vec<TruthJamb>,
}

/// How to generate the test set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TestSetOptions {
    /// Scans generated per seed (≥ 1). Default 100.
    pub scans_per_seed: usize,
    /// Seeds the defaults may be tuned on. Default 1–5.
    pub tune_seeds: Vec<u64>,
    /// Held-out seeds, only checked on. Default 101–105.
    pub check_seeds: Vec<u64>,
}

impl Default for TestSetOptions {
    fn default() -> Self {
        Self {
            scans_per_seed: 100,
            tune_seeds: (1..=5).collect(),
            check_seeds: (101..=105).collect(),
        }
    }
}

fn v(x: f64, y: f64) -> Vector2<f64> {
    Vector2::new(x, y)
}

/// The scans of one seed.
pub fn generate(seed: u64, scans: usize) -> Vec<TruthScan> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..scans).map(|k| one_scan(&mut rng, seed, k)).collect()
}

struct WorldTruth {
    world: World,
    kinds: Vec<SurfaceKind>,
    corners: Vec<(Vector2<f64>, [usize; 2])>,
    jambs: Vec<(Vector2<f64>, usize)>,
}

impl WorldTruth {
    fn add(&mut self, a: Vector2<f64>, b: Vector2<f64>, kind: SurfaceKind) -> usize {
        self.kinds.push(kind);
        self.world.add_wall(a, b)
    }
    /// A closed polygon whose consecutive edges meet at corners.
    fn add_polygon(&mut self, vs: &[Vector2<f64>], kind: SurfaceKind) {
        let n = vs.len();
        let ids: Vec<usize> = (0..n)
            .map(|i| self.add(vs[i], vs[(i + 1) % n], kind))
            .collect();
        for i in 0..n {
            self.corners
                .push((vs[(i + 1) % n], [ids[i], ids[(i + 1) % n]]));
        }
    }
}

fn one_scan(rng: &mut ChaCha8Rng, seed: u64, index: usize) -> TruthScan {
    let scanner = match rng.random_range(0..4) {
        0 | 1 => Scanner::Sick,
        2 => Scanner::Short8mCoarse,
        _ => Scanner::Short8mFine,
    };
    // Rooms up to 11 m long, so that an 8 m scanner sees no-return arcs.
    let (w, h) = (rng.random_range(4.0..11.0), rng.random_range(3.0..6.5));
    let robot = v(
        rng.random_range(1.0..w - 1.0),
        rng.random_range(1.0..h - 1.0),
    );
    let mut t = WorldTruth {
        world: World::default(),
        kinds: Vec::new(),
        corners: Vec::new(),
        jambs: Vec::new(),
    };
    let verts = [v(0.0, 0.0), v(w, 0.0), v(w, h), v(0.0, h)];
    // Doors: 1–2, on distinct walls long enough; closed or open.
    let n_doors = rng.random_range(1..=2usize);
    let mut door_on = [None::<bool>; 4];
    for _ in 0..n_doors {
        let k = rng.random_range(0..4usize);
        door_on[k] = Some(rng.random_bool(0.5));
    }
    // Wall pieces: first and last piece of each room wall, for the room corners.
    let mut first_piece = [0usize; 4];
    let mut last_piece = [0usize; 4];
    for k in 0..4 {
        let a = verts[k];
        let b = verts[(k + 1) % 4];
        let len = (b - a).norm();
        let dir = (b - a) / len;
        let out = v(dir.y, -dir.x);
        let width = rng.random_range(0.8..1.0);
        match door_on[k] {
            Some(open) if len >= 2.8 => {
                let s0 = rng.random_range(0.8..(len - 0.8 - width));
                let p0 = a + dir * s0;
                let p1 = p0 + dir * width;
                let w0 = t.add(a, p0, SurfaceKind::Wall);
                let w1 = t.add(p1, b, SurfaceKind::Wall);
                first_piece[k] = w0;
                last_piece[k] = w1;
                t.jambs.push((p0, w0));
                t.jambs.push((p1, w1));
                let depth = if open { 0.1 } else { 0.03 };
                let j0 = t.add(p0, p0 + out * depth, SurfaceKind::Jamb);
                let j1 = t.add(p1 + out * depth, p1, SurfaceKind::Jamb);
                t.corners.push((p0, [w0, j0]));
                t.corners.push((p1, [j1, w1]));
                if open {
                    let c = rng.random_range(1.2..2.5);
                    t.add(
                        p0 + out * c - dir * 3.0,
                        p1 + out * c + dir * 3.0,
                        SurfaceKind::Corridor,
                    );
                } else {
                    let leaf = t.add(p0 + out * depth, p1 + out * depth, SurfaceKind::Leaf);
                    t.corners.push((p0 + out * depth, [j0, leaf]));
                    t.corners.push((p1 + out * depth, [leaf, j1]));
                }
            }
            _ => {
                let id = t.add(a, b, SurfaceKind::Wall);
                first_piece[k] = id;
                last_piece[k] = id;
            }
        }
    }
    for k in 0..4 {
        t.corners.push((
            verts[(k + 1) % 4],
            [last_piece[k], first_piece[(k + 1) % 4]],
        ));
    }
    // Boxes and pillars away from the robot and from each other.
    let mut placed: Vec<(Vector2<f64>, f64)> = Vec::new();
    let n_boxes = rng.random_range(0..=2usize);
    let n_pillars = rng.random_range(0..=2usize);
    for k in 0..n_boxes + n_pillars {
        let pillar = k >= n_boxes;
        let (sx, sy): (f64, f64) = if pillar {
            (0.3, 0.3)
        } else {
            (rng.random_range(0.4..0.8), rng.random_range(0.4..0.8))
        };
        let r: f64 = 0.5 * (sx * sx + sy * sy).sqrt();
        for _ in 0..30 {
            let c = v(
                rng.random_range(0.3 + r..w - 0.3 - r),
                rng.random_range(0.3 + r..h - 0.3 - r),
            );
            let clear = (c - robot).norm() > 0.8 + r
                && placed.iter().all(|(q, rq)| (c - q).norm() > r + rq + 0.3);
            if clear {
                let phi = rng.random_range(-1.5..1.5);
                let l = Location::new(c.x, c.y, phi);
                let vs: Vec<Vector2<f64>> = [(-sx, -sy), (sx, -sy), (sx, sy), (-sx, sy)]
                    .iter()
                    .map(|&(x, y)| l.transform_point(&v(0.5 * x, 0.5 * y)))
                    .collect();
                let kind = if pillar {
                    SurfaceKind::Pillar
                } else {
                    SurfaceKind::Box
                };
                t.add_polygon(&vs, kind);
                placed.push((c, r));
                break;
            }
        }
    }
    let x_wr = Location::new(robot.x, robot.y, rng.random_range(-3.1..3.1));
    let template = scanner.template();
    let (scan, beams) = cast(rng, &t.world, &x_wr, &template);
    let x_rw = x_wr.inverse();
    let surfaces = t
        .world
        .walls
        .iter()
        .zip(&t.kinds)
        .map(|(wl, &kind)| Surface {
            a: x_rw.transform_point(&wl.a),
            b: x_rw.transform_point(&wl.b),
            kind,
        })
        .collect();
    TruthScan {
        seed,
        index,
        scanner,
        scan,
        beams,
        surfaces,
        corners: t
            .corners
            .iter()
            .map(|&(p, s)| TruthCorner {
                position: x_rw.transform_point(&p),
                surfaces: s,
            })
            .collect(),
        jambs: t
            .jambs
            .iter()
            .map(|&(p, wall)| TruthJamb {
                position: x_rw.transform_point(&p),
                wall,
            })
            .collect(),
    }
}

/// Ray-casts the beams with noise, then adds mixed pixels and spurious returns.
fn cast(
    rng: &mut ChaCha8Rng,
    world: &World,
    x_wr: &Location,
    template: &Scan,
) -> (Scan, Vec<BeamTruth>) {
    let x_ws = x_wr.compose(&template.x_rs);
    let o = x_ws.translation();
    let n = template.len();
    let mut scan = template.clone();
    let mut beams = vec![BeamTruth::NoReturn; n];
    let mut exact = vec![f64::INFINITY; n];
    let nm = template.noise;
    let unit = Normal::new(0.0, 1.0).unwrap_or_else(|_| unreachable!("σ = 1 is valid"));
    for i in 0..n {
        let th = x_ws.phi + template.angle(i) + nm.sigma_bearing * unit.sample(rng);
        let u = v(th.cos(), th.sin());
        match world.cast(&o, &u) {
            Some((r, id)) if r + 3.0 * nm.sigma_range_at(r) < template.max_range => {
                exact[i] = r;
                scan.ranges[i] = r + nm.sigma_range_at(r) * unit.sample(rng);
                beams[i] = BeamTruth::Surface(id);
            }
            _ => scan.ranges[i] = template.max_range,
        }
    }
    // Mixed pixels: at a discontinuity, the beam on the far side returns a range between.
    for i in 1..n {
        let (ra, rb) = (exact[i - 1], exact[i]);
        if !(ra.is_finite() && rb.is_finite()) || (ra - rb).abs() < 0.2 || !rng.random_bool(0.5) {
            continue;
        }
        let (far, near) = if rb > ra { (i, ra) } else { (i - 1, rb) };
        if !matches!(beams[far], BeamTruth::Surface(_)) {
            continue;
        }
        let rf = exact[far];
        let u: f64 = rng.random_range(0.2..0.8);
        scan.ranges[far] = near + u * (rf - near);
        if let BeamTruth::Surface(id) = beams[far] {
            beams[far] = BeamTruth::Mixed(id);
        }
    }
    // Isolated spurious short returns: 0–4, a third of the scans with two on one surface.
    let k = rng.random_range(0..=4usize);
    let mut spurious = |i: usize, rng: &mut ChaCha8Rng, beams: &mut [BeamTruth]| {
        if let BeamTruth::Surface(id) = beams[i]
            && exact[i] > 0.5
        {
            scan.ranges[i] = rng.random_range(0.1..0.7 * exact[i]);
            beams[i] = BeamTruth::Spurious(id);
        }
    };
    for _ in 0..k {
        let i = rng.random_range(1..n - 1);
        spurious(i, rng, &mut beams);
    }
    if rng.random_bool(0.33) {
        // Two more on the surface of one random beam, 5–40 beams apart.
        let i = rng.random_range(1..n - 1);
        if let BeamTruth::Surface(id) = beams[i] {
            let j = (i + rng.random_range(5..40)).min(n - 2);
            if beams[j] == BeamTruth::Surface(id) {
                spurious(i, rng, &mut beams);
                spurious(j, rng, &mut beams);
            }
        }
    }
    (scan, beams)
}

/// Writes scans of one scanner as a CARMEN log: `PARAM laser_front_laser_max` (the
/// no-return code), `laser_front_laser_resolution`, then one `FLASER` line per scan
/// (ranges to 1 mm, robot pose 0 0 0).
pub fn write_carmen(scans: &[&TruthScan], out: &mut impl std::io::Write) -> std::io::Result<()> {
    let Some(first) = scans.first() else {
        return Ok(());
    };
    let (_, inc, max) = first.scanner.geometry();
    writeln!(
        out,
        "# cps-laser synthetic test set, scanner {:?}",
        first.scanner
    )?;
    writeln!(out, "PARAM laser_front_laser_max {max:.3} nohost 0")?;
    writeln!(
        out,
        "PARAM laser_front_laser_resolution {:.2} nohost 0",
        inc.to_degrees()
    )?;
    let mut line = String::with_capacity(8 * first.scan.len() + 64);
    for (k, s) in scans.iter().enumerate() {
        use std::fmt::Write as _;
        line.clear();
        let _ = write!(line, "FLASER {}", s.scan.len());
        for r in &s.scan.ranges {
            let _ = write!(line, " {r:.3}");
        }
        let t = k as f64 * 0.1;
        let _ = write!(line, " 0 0 0 0 0 0 {t:.3} nohost {t:.3}");
        writeln!(out, "{line}")?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn seeds_are_reproducible_and_have_every_situation() {
        let a = generate(3, 40);
        assert_eq!(a, generate(3, 40));
        let count = |f: &dyn Fn(&BeamTruth) -> bool| {
            a.iter()
                .flat_map(|s| s.beams.iter())
                .filter(|b| f(b))
                .count()
        };
        assert!(count(&|b| matches!(b, BeamTruth::Spurious(_))) > 20);
        assert!(count(&|b| matches!(b, BeamTruth::Mixed(_))) > 20);
        assert!(count(&|b| matches!(b, BeamTruth::NoReturn)) > 20);
        let kinds: Vec<SurfaceKind> = a
            .iter()
            .flat_map(|s| s.surfaces.iter().map(|x| x.kind))
            .collect();
        for k in [
            SurfaceKind::Leaf,
            SurfaceKind::Corridor,
            SurfaceKind::Box,
            SurfaceKind::Pillar,
        ] {
            assert!(kinds.contains(&k), "{k:?}");
        }
        // The 8 m scanner's no-return code is its maximum range, exactly 8.000.
        let s8 = a.iter().find(|s| s.scanner != Scanner::Sick).unwrap();
        for (r, b) in s8.scan.ranges.iter().zip(&s8.beams) {
            if *b == BeamTruth::NoReturn {
                assert!((*r - 8.0).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn carmen_log_round_trips_through_the_reader() {
        let a = generate(5, 10);
        let short: Vec<&TruthScan> = a
            .iter()
            .filter(|s| s.scanner == Scanner::Short8mCoarse)
            .collect();
        let mut buf = Vec::new();
        write_carmen(&short, &mut buf).unwrap();
        let recs: Vec<_> = crate::carmen::CarmenReader::new(&buf[..])
            .lasers()
            .collect::<crate::Result<_>>()
            .unwrap();
        assert_eq!(recs.len(), short.len());
        for (r, s) in recs.iter().zip(&short) {
            assert!((r.scan.max_range - 8.0).abs() < 1e-12);
            let no_ret = s
                .beams
                .iter()
                .filter(|b| **b == BeamTruth::NoReturn)
                .count();
            assert_eq!(r.scan.len() - r.scan.valid_count(), no_ret);
        }
    }
}
