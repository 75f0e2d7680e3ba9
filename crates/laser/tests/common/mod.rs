//! Test helpers: seeded synthetic rooms (ray-cast), noise, and the detection metrics of
//! Nguyen et al. 2005. Shared by the integration tests and the benchmark.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use cps_laser::synthetic::World;
use cps_laser::{NoiseModel, Scan, ScanFeatures};
use cps_spmodel::{Location, normalize_angle};
use nalgebra::Vector2;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// A synthetic room and what is true about it.
pub struct Room {
    pub world: World,
    /// Corners of the room and of the boxes/pillars (world frame).
    pub corners: Vec<Vector2<f64>>,
    /// Ids of walls that are door leaves.
    pub leaves: Vec<usize>,
    /// Ids of surfaces that are not structure walls (jambs, boxes, pillars).
    pub clutter: Vec<usize>,
    /// Door frames: the two jambs of every door, in the wall plane (world frame).
    pub jambs: Vec<Vector2<f64>>,
}

pub fn v(x: f64, y: f64) -> Vector2<f64> {
    Vector2::new(x, y)
}

/// What to put into a room.
#[derive(Clone, Copy)]
pub struct RoomSpec {
    pub closed_doors: usize,
    pub open_doors: usize,
    pub boxes: usize,
    pub pillars: usize,
}

impl RoomSpec {
    pub fn cluttered() -> Self {
        RoomSpec {
            closed_doors: 1,
            open_doors: 1,
            boxes: 1,
            pillars: 1,
        }
    }
    pub fn empty() -> Self {
        RoomSpec {
            closed_doors: 0,
            open_doors: 0,
            boxes: 0,
            pillars: 0,
        }
    }
}

/// A rectangular room `w × h` (origin at its lower-left corner) with doors (closed: a leaf
/// set back 3 cm; open: a corridor wall 1.5 m behind), boxes and pillars.
pub fn make_room(
    rng: &mut ChaCha8Rng,
    spec: RoomSpec,
    robot: &Vector2<f64>,
    w: f64,
    h: f64,
) -> Room {
    let mut world = World::default();
    let mut corners = vec![v(0.0, 0.0), v(w, 0.0), v(w, h), v(0.0, h)];
    let mut leaves = Vec::new();
    let mut clutter = Vec::new();
    let mut jambs = Vec::new();
    // Doors on distinct walls: wall k runs from corners[k] to corners[k+1].
    let verts = corners.clone();
    let n_doors = spec.closed_doors + spec.open_doors;
    let mut door_wall = [usize::MAX; 4];
    for d in 0..n_doors.min(4) {
        let k = (d * 2 + rng.random_range(0..2)) % 4;
        door_wall[k] = d;
    }
    for k in 0..4 {
        let a = verts[k];
        let b = verts[(k + 1) % 4];
        let len = (b - a).norm();
        let dir = (b - a) / len;
        let out = v(dir.y, -dir.x); // outward normal (the room is counter-clockwise)
        if door_wall[k] == usize::MAX || len < 2.5 {
            world.add_wall(a, b);
            continue;
        }
        let open = door_wall[k] >= spec.closed_doors;
        let width = 0.9;
        let s0 = rng.random_range(0.8..(len - 0.8 - width));
        let p0 = a + dir * s0;
        let p1 = p0 + dir * width;
        world.add_wall(a, p0);
        world.add_wall(p1, b);
        jambs.push(p0);
        jambs.push(p1);
        if open {
            // Jambs 10 cm deep and a corridor wall 1.5 m behind.
            clutter.push(world.add_wall(p0, p0 + out * 0.1));
            clutter.push(world.add_wall(p1 + out * 0.1, p1));
            world.add_wall(p0 + out * 1.5 - dir * 3.0, p1 + out * 1.5 + dir * 3.0);
        } else {
            let d = 0.03;
            clutter.push(world.add_wall(p0, p0 + out * d));
            let id = world.add_wall(p0 + out * d, p1 + out * d);
            clutter.push(world.add_wall(p1 + out * d, p1));
            leaves.push(id);
        }
    }
    let place = |rng: &mut ChaCha8Rng, size: f64| -> Option<(Vector2<f64>, f64)> {
        for _ in 0..50 {
            let c = v(
                rng.random_range(0.6..w - 0.6),
                rng.random_range(0.6..h - 0.6),
            );
            if (c - robot).norm() > 1.0 + size {
                return Some((c, rng.random_range(-1.5..1.5)));
            }
        }
        None
    };
    let mut add_block = |world: &mut World,
                         clutter: &mut Vec<usize>,
                         c: Vector2<f64>,
                         sx: f64,
                         sy: f64,
                         phi: f64| {
        clutter.extend(world.add_box(c, sx, sy, phi));
        let l = Location::new(c.x, c.y, phi);
        for (x, y) in [(-sx, -sy), (sx, -sy), (sx, sy), (-sx, sy)] {
            corners.push(l.transform_point(&v(0.5 * x, 0.5 * y)));
        }
    };
    for _ in 0..spec.boxes {
        let (sx, sy): (f64, f64) = (rng.random_range(0.4..0.8), rng.random_range(0.4..0.8));
        if let Some((c, phi)) = place(rng, sx.max(sy)) {
            add_block(&mut world, &mut clutter, c, sx, sy, phi);
        }
    }
    for _ in 0..spec.pillars {
        if let Some((c, phi)) = place(rng, 0.3) {
            add_block(&mut world, &mut clutter, c, 0.3, 0.3, phi);
        }
    }
    Room {
        world,
        corners,
        leaves,
        clutter,
        jambs,
    }
}

/// A noisy scan of `world` from `x_wr`: ranges with N(0, σᵣ(r)²) noise, beams cast at
/// bearings perturbed by N(0, σθ²), `spurious` random beams replaced by short returns.
/// Returns the scan and the id of the wall each beam hit (None for no hit or spurious).
pub fn noisy_scan(
    rng: &mut ChaCha8Rng,
    world: &World,
    x_wr: &Location,
    template: &Scan,
    spurious: usize,
) -> (Scan, Vec<Option<usize>>) {
    let x_ws = x_wr.compose(&template.x_rs);
    let o = x_ws.translation();
    let mut scan = template.clone();
    let mut ids = vec![None; template.len()];
    let nm: NoiseModel = template.noise;
    let unit = Normal::new(0.0, 1.0).unwrap();
    for (i, id) in ids.iter_mut().enumerate() {
        let th = x_ws.phi + template.angle(i) + nm.sigma_bearing * unit.sample(rng);
        let u = v(th.cos(), th.sin());
        match world.cast(&o, &u) {
            Some((r, wid)) if r < template.max_range => {
                scan.ranges[i] = r + nm.sigma_range_at(r) * unit.sample(rng);
                *id = Some(wid);
            }
            _ => scan.ranges[i] = template.max_range,
        }
    }
    for _ in 0..spurious {
        let i = rng.random_range(0..template.len());
        scan.ranges[i] = rng.random_range(0.1..1.0);
        ids[i] = None;
    }
    (scan, ids)
}

/// A 361-beam, 0.5° SICK LMS-200 scan template over the front half-plane.
pub fn sick_template() -> Scan {
    Scan::uniform(
        -std::f64::consts::FRAC_PI_2,
        0.5f64.to_radians(),
        vec![0.0; 361],
    )
    .with_range_limits(0.02, 30.0)
}

/// The true line (ρ ≥ 0, α) of a wall in the robot frame.
pub fn true_line(world: &World, id: usize, x_wr: &Location) -> (f64, f64) {
    let w = &world.walls[id];
    let a = x_wr.inverse_transform_point(&w.a);
    let b = x_wr.inverse_transform_point(&w.b);
    let d = (b - a).normalize();
    let n = v(-d.y, d.x);
    let rho = n.dot(&a);
    let (rho, n) = if rho < 0.0 { (-rho, -n) } else { (rho, n) };
    (rho, n.y.atan2(n.x))
}

/// Per-scan evaluation against the truth.
#[derive(Default, Debug, Clone)]
pub struct Eval {
    /// True walls that should be found (enough hits, long enough).
    pub true_walls: usize,
    /// Of them, found by at least one segment.
    pub detected: usize,
    pub leaves_true: usize,
    pub leaves_detected: usize,
    pub segments: usize,
    pub false_segments: usize,
    /// (ρ error, α error, NEES) of matched wall segments ≥ `MIN_ACCURACY_LENGTH`.
    pub errors: Vec<(f64, f64, f64)>,
    /// NEES of every matched segment.
    pub nees: Vec<f64>,
    /// NEES of the matched segments whose points all lie on their surface.
    pub nees_pure: Vec<f64>,
    /// Distance of every corner feature to the nearest true corner.
    pub corner_errors: Vec<f64>,
    /// Visible true corners (both walls well hit near it) and how many were found.
    pub corners_true: usize,
    pub corners_found: usize,
    /// Distance of every door-frame feature to the nearest true vertical edge (jamb or
    /// corner), and the number of visible jambs (a wall segment ends within 5 cm) found.
    pub door_errors: Vec<f64>,
    /// NEES of the corner and door-frame positions against the nearest true edge (2 dof).
    pub corner_nees: Vec<f64>,
    pub door_nees: Vec<f64>,
}

impl Eval {
    pub fn add(&mut self, o: &Eval) {
        self.true_walls += o.true_walls;
        self.detected += o.detected;
        self.leaves_true += o.leaves_true;
        self.leaves_detected += o.leaves_detected;
        self.segments += o.segments;
        self.false_segments += o.false_segments;
        self.errors.extend_from_slice(&o.errors);
        self.nees.extend_from_slice(&o.nees);
        self.nees_pure.extend_from_slice(&o.nees_pure);
        self.corner_errors.extend_from_slice(&o.corner_errors);
        self.corners_true += o.corners_true;
        self.corners_found += o.corners_found;
        self.door_errors.extend_from_slice(&o.door_errors);
        self.corner_nees.extend_from_slice(&o.corner_nees);
        self.door_nees.extend_from_slice(&o.door_nees);
    }
    pub fn detection_rate(&self) -> f64 {
        self.detected as f64 / self.true_walls.max(1) as f64
    }
    pub fn false_rate(&self) -> f64 {
        self.false_segments as f64 / self.segments.max(1) as f64
    }
    pub fn std(&self) -> (f64, f64) {
        let n = self.errors.len().max(1) as f64;
        let (mr, ma) = self
            .errors
            .iter()
            .fold((0.0, 0.0), |(a, b), e| (a + e.0 / n, b + e.1 / n));
        let (vr, va) = self.errors.iter().fold((0.0, 0.0), |(a, b), e| {
            (a + (e.0 - mr).powi(2) / n, b + (e.1 - ma).powi(2) / n)
        });
        (vr.sqrt(), va.sqrt())
    }
    pub fn mean_nees_pure(&self) -> f64 {
        self.nees_pure.iter().sum::<f64>() / self.nees_pure.len().max(1) as f64
    }
    pub fn mean_nees(&self) -> f64 {
        self.nees.iter().sum::<f64>() / self.nees.len().max(1) as f64
    }
}

/// Minimum beams on a structure wall, and visible length, for it to count as a true wall.
pub const MIN_HITS: usize = 20;
pub const MIN_VISIBLE: f64 = 0.5;
/// Segments at least this long enter the accuracy figures.
pub const MIN_ACCURACY_LENGTH: f64 = 1.0;
/// χ²(2) at 99.9 %: a segment whose stated covariance covers its error is not false.
pub const GATE: f64 = 13.8155;

/// Evaluates one segmented scan.
pub fn evaluate(room: &Room, x_wr: &Location, ids: &[Option<usize>], f: &ScanFeatures) -> Eval {
    let nw = room.world.walls.len();
    // Hits and visible extent per wall.
    let mut hits = vec![0usize; nw];
    let mut ext = vec![(f64::INFINITY, f64::NEG_INFINITY); nw];
    for p in &f.points {
        if let Some(id) = ids[p.beam] {
            hits[id] += 1;
            let w = &room.world.walls[id];
            let d = (w.b - w.a).normalize();
            let q = x_wr.transform_point(&p.pos);
            let t = (q - w.a).dot(&d);
            ext[id] = (ext[id].0.min(t), ext[id].1.max(t));
        }
    }
    let is_true: Vec<bool> = (0..nw)
        .map(|i| {
            hits[i] >= MIN_HITS && ext[i].1 - ext[i].0 >= MIN_VISIBLE && !room.clutter.contains(&i)
        })
        .collect();
    let mut found = vec![false; nw];
    let mut e = Eval {
        segments: f.segments.len(),
        ..Default::default()
    };
    for s in &f.segments {
        let mut count = vec![0usize; nw];
        for p in &f.points[s.first..=s.last] {
            if let Some(id) = ids[p.beam] {
                count[id] += 1;
            }
        }
        let (best, &c) = count.iter().enumerate().max_by_key(|(_, c)| **c).unwrap();
        let frac = c as f64 / s.num_points() as f64;
        let (rho, alpha) = true_line(&room.world, best, x_wr);
        let er = s.line.rho - rho;
        let ea = normalize_angle(s.line.alpha - alpha);
        let ev = nalgebra::Vector2::new(er, ea);
        let nees = (ev.transpose() * s.line.cov.try_inverse().unwrap() * ev)[(0, 0)];
        let close = er.abs() < 0.05 && ea.abs() < 3f64.to_radians();
        if frac >= 0.8 && (close || nees < GATE) {
            found[best] = true;
            e.nees.push(nees);
            if frac >= 0.999 {
                e.nees_pure.push(nees);
            }
            if s.length() >= MIN_ACCURACY_LENGTH && !room.clutter.contains(&best) {
                e.errors.push((er, ea, nees));
            }
        } else {
            e.false_segments += 1;
        }
    }
    for i in 0..nw {
        if is_true[i] {
            e.true_walls += 1;
            if found[i] {
                e.detected += 1;
            }
            if room.leaves.contains(&i) {
                e.leaves_true += 1;
                if found[i] {
                    e.leaves_detected += 1;
                }
            }
        }
    }
    let x_rw = x_wr.inverse();
    let corners: Vec<Vector2<f64>> = room
        .corners
        .iter()
        .map(|c| x_rw.transform_point(c))
        .collect();
    let jambs: Vec<Vector2<f64>> = room.jambs.iter().map(|c| x_rw.transform_point(c)).collect();
    for pf in &f.features {
        if pf.kind == cps_laser::FeatureKind::DoorFrame {
            let p = pf.position();
            let d = jambs
                .iter()
                .chain(corners.iter())
                .map(|c| (c - p).norm())
                .fold(f64::INFINITY, f64::min);
            e.door_errors.push(d);
            if let Some(c) = jambs
                .iter()
                .chain(corners.iter())
                .find(|c| (*c - p).norm() <= d)
            {
                let r = p - c;
                e.door_nees
                    .push((r.transpose() * pf.covariance().try_inverse().unwrap() * r)[(0, 0)]);
            }
        }
        if matches!(
            pf.kind,
            cps_laser::FeatureKind::ConcaveCorner | cps_laser::FeatureKind::ConvexCorner
        ) {
            let p = pf.position();
            let d = corners
                .iter()
                .map(|c| (c - p).norm())
                .fold(f64::INFINITY, f64::min);
            e.corner_errors.push(d);
            if let Some(c) = corners.iter().find(|c| (*c - p).norm() <= d) {
                let r = p - c;
                e.corner_nees
                    .push((r.transpose() * pf.covariance().try_inverse().unwrap() * r)[(0, 0)]);
            }
        }
    }
    e
}
