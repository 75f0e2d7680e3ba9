//! The simulated world: walls (segments with the free side on their left), vertical edges
//! (where walls meet: concave or convex corners, door frames), and ray casting.
//!
//! The world is built from the scenario's painted rectangles on a *compressed grid*: the
//! distinct x and y coordinates of all rectangles cut the plane into cells, each labelled
//! free / recess / doorway / solid (wall, door, column). Walls are the cell sides between a
//! free and a solid cell, merged into maximal runs; every run ends at a grid vertex, which is
//! a vertical edge. This is exact (no rasterisation): coordinates are the scenario's own,
//! snapped to 1 µm.
//!
//! Vertex classification from the four cells around it: one free cell → **concave** corner
//! (a room corner seen from inside), three free → **convex** corner (a protruding wall),
//! two free side by side → a **flat** point where the wall's material changes. A vertex
//! touching a recess, doorway or door leaf is a **door frame**.

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

use crate::error::{Result, SimError};
use crate::scenario::{Side, Surface, WorldSpec};

/// What a vertical edge is, as the a priori map calls it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EdgeKind {
    /// A wall corner.
    Corner,
    /// A door frame (corner of a door recess or doorway).
    DoorFrame,
}

/// The shape of the free space at a vertical edge.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CornerShape {
    /// Free space spans 90° (a room corner, seen from inside).
    Concave,
    /// Free space spans 270° (a protruding corner).
    Convex,
    /// Free space spans 180°: a change of material along a straight wall.
    Flat,
}

/// A vertical edge of the world (a point in the plan), with its true position.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VerticalEdge {
    /// Index in [`World::edges`].
    pub id: usize,
    /// True position in the world frame (m).
    pub position: Vector2<f64>,
    /// Corner or door frame.
    pub kind: EdgeKind,
    /// Concave, convex or flat.
    pub shape: CornerShape,
    /// The walls that end here (indices into [`World::walls`]), usually two.
    pub walls: Vec<usize>,
}

/// A wall: a segment from `start` to `end` with the free space on its left.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Wall {
    /// Index in [`World::walls`].
    pub id: usize,
    /// Start point (m).
    pub start: Vector2<f64>,
    /// End point (m).
    pub end: Vector2<f64>,
    /// Unit normal pointing into the free space (the left of start → end).
    pub normal: Vector2<f64>,
    /// Material.
    pub surface: Surface,
    /// Vertical edge at `start`.
    pub start_edge: usize,
    /// Vertical edge at `end`.
    pub end_edge: usize,
}

impl Wall {
    /// Length (m).
    pub fn length(&self) -> f64 {
        (self.end - self.start).norm()
    }

    /// Euclidean distance from `p` to the segment (m).
    pub fn distance_to(&self, p: &Vector2<f64>) -> f64 {
        let e = self.end - self.start;
        let l2 = e.norm_squared();
        let s = if l2 > 0.0 {
            ((p - self.start).dot(&e) / l2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (self.start + e * s - p).norm()
    }
}

/// A ray hit: which wall, at which distance and abscissa along the wall.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// The wall hit.
    pub wall: usize,
    /// Distance along the ray (m).
    pub t: f64,
    /// Abscissa of the hit point along the wall from its start (m).
    pub s: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Cell {
    Free,
    Recess,
    Doorway,
    Solid(Surface),
}

impl Cell {
    fn is_free(self) -> bool {
        matches!(self, Cell::Free | Cell::Recess | Cell::Doorway)
    }
    fn is_door_related(self) -> bool {
        matches!(
            self,
            Cell::Recess | Cell::Doorway | Cell::Solid(Surface::Door)
        )
    }
}

/// The built world: walls, vertical edges, the labelled grid and a bucket index for rays.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct World {
    /// Floor-to-ceiling height (m).
    pub wall_height: f64,
    /// The walls.
    pub walls: Vec<Wall>,
    /// The vertical edges.
    pub edges: Vec<VerticalEdge>,
    /// Bounding box of all walls `[x0, y0, x1, y1]` (m).
    pub bounds: [f64; 4],
    #[serde(skip)]
    index: BucketIndex,
    #[serde(skip)]
    grid: LabelGrid,
}

#[derive(Debug, Clone, Default)]
struct LabelGrid {
    xs: Vec<f64>,
    ys: Vec<f64>,
    cells: Vec<Cell>,
}

impl LabelGrid {
    fn nx(&self) -> usize {
        self.xs.len().saturating_sub(1)
    }
    fn ny(&self) -> usize {
        self.ys.len().saturating_sub(1)
    }
    fn at(&self, i: usize, j: usize) -> Cell {
        self.cells[j * self.nx() + i]
    }
    fn cell_of(&self, p: &Vector2<f64>) -> Option<Cell> {
        let i = self.xs.partition_point(|&x| x <= p.x);
        let j = self.ys.partition_point(|&y| y <= p.y);
        if i == 0 || j == 0 || i > self.nx() || j > self.ny() {
            return None;
        }
        Some(self.at(i - 1, j - 1))
    }
}

const SNAP: f64 = 1e6;

fn snap(v: f64) -> i64 {
    (v * SNAP).round() as i64
}

fn unsnap(q: i64) -> f64 {
    q as f64 / SNAP
}

impl World {
    /// Builds the world from its description.
    ///
    /// # Errors
    /// [`SimError::InvalidRectangle`] for an empty, inverted or non-finite rectangle;
    /// [`SimError::DegenerateWorld`] when nothing is free or two solid cells touch only at a
    /// corner (a pinch the corner classification cannot name).
    pub fn build(spec: &WorldSpec) -> Result<World> {
        // Expand repeats into concrete painting operations, in painting order.
        enum Op {
            Paint([i64; 4], Cell),
            Leaf([i64; 4]),
        }
        let mut ops: Vec<Op> = Vec::new();
        let push_rect = |list: &'static str,
                         index: usize,
                         rect: [f64; 4],
                         repeat: usize,
                         step: [f64; 2]|
         -> Result<Vec<[i64; 4]>> {
            let bad = || SimError::InvalidRectangle { list, index, rect };
            if rect.iter().chain(step.iter()).any(|v| !v.is_finite())
                || rect[0] >= rect[2]
                || rect[1] >= rect[3]
                || repeat == 0
            {
                return Err(bad());
            }
            let mut out = Vec::with_capacity(repeat);
            for k in 0..repeat {
                let (ox, oy) = (step[0] * k as f64, step[1] * k as f64);
                let r = [
                    snap(rect[0] + ox),
                    snap(rect[1] + oy),
                    snap(rect[2] + ox),
                    snap(rect[3] + oy),
                ];
                if r[0] >= r[2] || r[1] >= r[3] {
                    return Err(bad());
                }
                out.push(r);
            }
            Ok(out)
        };
        for (i, a) in spec.free.iter().enumerate() {
            for r in push_rect("free", i, a.rect, a.repeat, a.step)? {
                ops.push(Op::Paint(r, Cell::Free));
            }
        }
        for (i, a) in spec.solid.iter().enumerate() {
            for r in push_rect("solid", i, a.rect, a.repeat, a.step)? {
                ops.push(Op::Paint(r, Cell::Solid(a.surface)));
            }
        }
        for (i, a) in spec.opening.iter().enumerate() {
            for r in push_rect("opening", i, a.rect, a.repeat, a.step)? {
                ops.push(Op::Paint(r, Cell::Doorway));
            }
        }
        for (i, d) in spec.door.iter().enumerate() {
            if !(d.leaf_thickness.is_finite() && d.leaf_thickness > 0.0) {
                return Err(SimError::InvalidParameter {
                    name: format!("world.door[{i}].leaf_thickness"),
                    value: d.leaf_thickness.to_string(),
                    reason: "must be finite and > 0".into(),
                });
            }
            let t = snap(d.leaf_thickness);
            for r in push_rect("door", i, d.rect, d.repeat, d.step)? {
                ops.push(Op::Paint(r, Cell::Recess));
                let leaf = match d.leaf {
                    Side::North => [r[0], r[3], r[2], r[3] + t],
                    Side::South => [r[0], r[1] - t, r[2], r[1]],
                    Side::East => [r[2], r[1], r[2] + t, r[3]],
                    Side::West => [r[0] - t, r[1], r[0], r[3]],
                };
                ops.push(Op::Leaf(leaf));
            }
        }
        if ops.is_empty() {
            return Err(SimError::DegenerateWorld("no free area".into()));
        }
        // Compressed coordinates with a solid margin around everything.
        let mut xq: Vec<i64> = Vec::new();
        let mut yq: Vec<i64> = Vec::new();
        for op in &ops {
            let r = match op {
                Op::Paint(r, _) | Op::Leaf(r) => r,
            };
            xq.extend([r[0], r[2]]);
            yq.extend([r[1], r[3]]);
        }
        let margin = snap(1.0);
        let (xmin, xmax) = (
            xq.iter().copied().min().unwrap_or(0),
            xq.iter().copied().max().unwrap_or(0),
        );
        let (ymin, ymax) = (
            yq.iter().copied().min().unwrap_or(0),
            yq.iter().copied().max().unwrap_or(0),
        );
        xq.extend([xmin - margin, xmax + margin]);
        yq.extend([ymin - margin, ymax + margin]);
        xq.sort_unstable();
        xq.dedup();
        yq.sort_unstable();
        yq.dedup();
        let (nx, ny) = (xq.len() - 1, yq.len() - 1);
        let mut cells = vec![Cell::Solid(Surface::Wall); nx * ny];
        let range = |q: &[i64], a: i64, b: i64| {
            (q.partition_point(|&v| v < a), q.partition_point(|&v| v < b))
        };
        for op in &ops {
            match op {
                Op::Paint(r, c) => {
                    let (i0, i1) = range(&xq, r[0], r[2]);
                    let (j0, j1) = range(&yq, r[1], r[3]);
                    for j in j0..j1 {
                        for i in i0..i1 {
                            cells[j * nx + i] = *c;
                        }
                    }
                }
                Op::Leaf(r) => {
                    let (i0, i1) = range(&xq, r[0], r[2]);
                    let (j0, j1) = range(&yq, r[1], r[3]);
                    for j in j0..j1 {
                        for i in i0..i1 {
                            if !cells[j * nx + i].is_free() {
                                cells[j * nx + i] = Cell::Solid(Surface::Door);
                            }
                        }
                    }
                }
            }
        }
        let grid = LabelGrid {
            xs: xq.iter().map(|&q| unsnap(q)).collect(),
            ys: yq.iter().map(|&q| unsnap(q)).collect(),
            cells,
        };
        Self::from_grid(grid, spec.wall_height)
    }

    fn from_grid(grid: LabelGrid, wall_height: f64) -> Result<World> {
        let (nx, ny) = (grid.nx(), grid.ny());
        // Wall runs: (start vertex (i,j), end vertex (i,j), surface).
        let mut runs: Vec<Run> = Vec::new();
        // Horizontal lines y = ys[j], cells below (j-1) and above (j).
        for j in 1..ny {
            let mut i = 0;
            while i < nx {
                let (b, a) = (grid.at(i, j - 1), grid.at(i, j));
                let key = boundary_key(b, a);
                if let Some((free_first, surf)) = key {
                    let i0 = i;
                    while i < nx && boundary_key(grid.at(i, j - 1), grid.at(i, j)) == key {
                        i += 1;
                    }
                    // free below (free_first): normal −y, direction −x.
                    if free_first {
                        runs.push(((i, j), (i0, j), surf));
                    } else {
                        runs.push(((i0, j), (i, j), surf));
                    }
                } else {
                    i += 1;
                }
            }
        }
        // Vertical lines x = xs[i], cells left (i-1) and right (i).
        for i in 1..nx {
            let mut j = 0;
            while j < ny {
                let key = boundary_key(grid.at(i - 1, j), grid.at(i, j));
                if let Some((free_first, surf)) = key {
                    let j0 = j;
                    while j < ny && boundary_key(grid.at(i - 1, j), grid.at(i, j)) == key {
                        j += 1;
                    }
                    // free left (free_first): normal −x, direction +y.
                    if free_first {
                        runs.push(((i, j0), (i, j), surf));
                    } else {
                        runs.push(((i, j), (i, j0), surf));
                    }
                } else {
                    j += 1;
                }
            }
        }
        if runs.is_empty() {
            return Err(SimError::DegenerateWorld("no walls".into()));
        }
        // Deterministic vertex numbering: sorted by (x, y).
        let mut verts: Vec<(usize, usize)> = runs.iter().flat_map(|r| [r.0, r.1]).collect();
        verts.sort_unstable();
        verts.dedup();
        let vid = |v: (usize, usize)| verts.binary_search(&v).unwrap_or(0);
        let mut edges: Vec<VerticalEdge> = Vec::with_capacity(verts.len());
        for (id, &(i, j)) in verts.iter().enumerate() {
            let around = [
                grid.at(i - 1, j - 1),
                grid.at(i, j - 1),
                grid.at(i - 1, j),
                grid.at(i, j),
            ];
            let free: Vec<bool> = around.iter().map(|c| c.is_free()).collect();
            let n_free = free.iter().filter(|&&f| f).count();
            let shape = match n_free {
                1 => CornerShape::Concave,
                3 => CornerShape::Convex,
                2 => {
                    // diagonal pair (0,3) or (1,2) is a pinch
                    if free[0] == free[3] {
                        return Err(SimError::DegenerateWorld(format!(
                            "solids touch only at a corner at ({:.3}, {:.3}) m",
                            grid.xs[i], grid.ys[j]
                        )));
                    }
                    CornerShape::Flat
                }
                _ => {
                    return Err(SimError::DegenerateWorld(format!(
                        "inconsistent vertex at ({:.3}, {:.3}) m",
                        grid.xs[i], grid.ys[j]
                    )));
                }
            };
            let kind = if around.iter().any(|c| c.is_door_related()) {
                EdgeKind::DoorFrame
            } else {
                EdgeKind::Corner
            };
            edges.push(VerticalEdge {
                id,
                position: Vector2::new(grid.xs[i], grid.ys[j]),
                kind,
                shape,
                walls: Vec::new(),
            });
        }
        // Walls sorted deterministically by their start vertex then end vertex.
        runs.sort_unstable_by_key(|r| (r.0, r.1));
        let mut walls = Vec::with_capacity(runs.len());
        for (id, &(a, b, surface)) in runs.iter().enumerate() {
            let (ea, eb) = (vid(a), vid(b));
            let start = edges[ea].position;
            let end = edges[eb].position;
            let d = (end - start).normalize();
            let normal = Vector2::new(-d.y, d.x);
            edges[ea].walls.push(id);
            edges[eb].walls.push(id);
            walls.push(Wall {
                id,
                start,
                end,
                normal,
                surface,
                start_edge: ea,
                end_edge: eb,
            });
        }
        let mut bounds = [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ];
        for w in &walls {
            for p in [w.start, w.end] {
                bounds[0] = bounds[0].min(p.x);
                bounds[1] = bounds[1].min(p.y);
                bounds[2] = bounds[2].max(p.x);
                bounds[3] = bounds[3].max(p.y);
            }
        }
        let index = BucketIndex::new(&walls, bounds, 1.0);
        Ok(World {
            wall_height,
            walls,
            edges,
            bounds,
            index,
            grid,
        })
    }

    /// True if `p` lies in free space (a room, corridor, recess or doorway).
    pub fn is_free(&self, p: &Vector2<f64>) -> bool {
        self.grid.cell_of(p).is_some_and(Cell::is_free)
    }

    /// Distance from `p` to the nearest wall (m).
    pub fn clearance(&self, p: &Vector2<f64>) -> f64 {
        self.walls
            .iter()
            .map(|w| w.distance_to(p))
            .fold(f64::INFINITY, f64::min)
    }

    /// Casts a ray from `origin` along the unit direction `dir`; returns the first wall hit
    /// from its free side within `max_t` metres.
    ///
    /// The walls are bucketed in a uniform 1 m grid traversed with the Amanatides–Woo
    /// algorithm, so the cost grows with the distance travelled, not with the world's size.
    pub fn cast(&self, origin: &Vector2<f64>, dir: &Vector2<f64>, max_t: f64) -> Option<Hit> {
        self.index.cast(&self.walls, origin, dir, max_t)
    }

    /// Number of vertical edges of each kind: (corners, door frames).
    pub fn edge_counts(&self) -> (usize, usize) {
        let doors = self
            .edges
            .iter()
            .filter(|e| e.kind == EdgeKind::DoorFrame)
            .count();
        (self.edges.len() - doors, doors)
    }

    /// Whether the vertical edge `id` is visible from `p`: the segment from `p` to it is not
    /// blocked by a wall (walls ending at the edge itself do not count).
    pub fn edge_visible_from(&self, id: usize, p: &Vector2<f64>) -> bool {
        let Some(e) = self.edges.get(id) else {
            return false;
        };
        let d = e.position - p;
        let dist = d.norm();
        if dist < 1e-9 {
            return false;
        }
        let dir = d / dist;
        match self.cast(p, &dir, dist + 1e-6) {
            None => true,
            Some(h) => {
                let w = &self.walls[h.wall];
                h.t >= dist - 1e-6 || w.start_edge == id || w.end_edge == id
            }
        }
    }
}

/// A wall run: start vertex, end vertex (grid indices), material.
type Run = ((usize, usize), (usize, usize), Surface);

/// `Some((free_first, surface))` when exactly one of the two cells is free.
fn boundary_key(first: Cell, second: Cell) -> Option<(bool, Surface)> {
    match (first, second) {
        (a, Cell::Solid(s)) if a.is_free() => Some((true, s)),
        (Cell::Solid(s), b) if b.is_free() => Some((false, s)),
        _ => None,
    }
}

/// Intersection of the ray `o + t d` with wall `w`, from its free side only.
#[inline]
pub(crate) fn intersect(w: &Wall, o: &Vector2<f64>, d: &Vector2<f64>) -> Option<(f64, f64)> {
    if d.dot(&w.normal) >= 0.0 {
        return None; // parallel or seen from behind
    }
    let e = w.end - w.start;
    let denom = d.x * e.y - d.y * e.x; // cross(d, e)
    if denom.abs() < 1e-15 {
        return None;
    }
    let q = w.start - o;
    let t = (q.x * e.y - q.y * e.x) / denom;
    let u = (q.x * d.y - q.y * d.x) / denom;
    if t >= 0.0 && (-1e-12..=1.0 + 1e-12).contains(&u) {
        Some((t, u.clamp(0.0, 1.0) * e.norm()))
    } else {
        None
    }
}

#[derive(Debug, Clone, Default)]
struct BucketIndex {
    x0: f64,
    y0: f64,
    cell: f64,
    nx: usize,
    ny: usize,
    buckets: Vec<Vec<usize>>,
}

impl BucketIndex {
    fn new(walls: &[Wall], bounds: [f64; 4], cell: f64) -> Self {
        let x0 = bounds[0] - cell;
        let y0 = bounds[1] - cell;
        let nx = (((bounds[2] - x0) / cell).ceil() as usize + 2).max(1);
        let ny = (((bounds[3] - y0) / cell).ceil() as usize + 2).max(1);
        let mut buckets = vec![Vec::new(); nx * ny];
        for w in walls {
            // Conservative: every bucket the segment's bounding box (grown a little) touches.
            let (ax, bx) = (w.start.x.min(w.end.x), w.start.x.max(w.end.x));
            let (ay, by) = (w.start.y.min(w.end.y), w.start.y.max(w.end.y));
            let i0 = (((ax - x0) / cell).floor() as isize - 1).max(0) as usize;
            let i1 = ((((bx - x0) / cell).floor() as isize + 1).max(0) as usize).min(nx - 1);
            let j0 = (((ay - y0) / cell).floor() as isize - 1).max(0) as usize;
            let j1 = ((((by - y0) / cell).floor() as isize + 1).max(0) as usize).min(ny - 1);
            for j in j0..=j1 {
                for i in i0..=i1 {
                    buckets[j * nx + i].push(w.id);
                }
            }
        }
        Self {
            x0,
            y0,
            cell,
            nx,
            ny,
            buckets,
        }
    }

    fn cast(&self, walls: &[Wall], o: &Vector2<f64>, d: &Vector2<f64>, max_t: f64) -> Option<Hit> {
        if self.buckets.is_empty() {
            return None;
        }
        let fx = (o.x - self.x0) / self.cell;
        let fy = (o.y - self.y0) / self.cell;
        let mut i = fx.floor() as isize;
        let mut j = fy.floor() as isize;
        let step_i: isize = if d.x >= 0.0 { 1 } else { -1 };
        let step_j: isize = if d.y >= 0.0 { 1 } else { -1 };
        let next_boundary = |f: f64, dir: f64| {
            if dir > 0.0 {
                (f.floor() + 1.0 - f) * self.cell / dir
            } else if dir < 0.0 {
                (f - f.floor()) * self.cell / -dir
            } else {
                f64::INFINITY
            }
        };
        let mut t_max_x = next_boundary(fx, d.x);
        let mut t_max_y = next_boundary(fy, d.y);
        let t_delta_x = if d.x != 0.0 {
            self.cell / d.x.abs()
        } else {
            f64::INFINITY
        };
        let t_delta_y = if d.y != 0.0 {
            self.cell / d.y.abs()
        } else {
            f64::INFINITY
        };
        let mut best: Option<Hit> = None;
        let mut t_cell_start = 0.0;
        loop {
            if i < 0 || j < 0 || i as usize >= self.nx || j as usize >= self.ny {
                break;
            }
            for &wi in &self.buckets[j as usize * self.nx + i as usize] {
                let w = &walls[wi];
                if let Some((t, s)) = intersect(w, o, d)
                    && t <= max_t
                    && best.is_none_or(|b| t.total_cmp(&b.t).then(wi.cmp(&b.wall)).is_lt())
                {
                    best = Some(Hit { wall: wi, t, s });
                }
            }
            let t_cell_end = t_max_x.min(t_max_y);
            if let Some(b) = best
                && b.t <= t_cell_end
            {
                return best;
            }
            if t_cell_start > max_t {
                break;
            }
            t_cell_start = t_cell_end;
            if t_max_x < t_max_y {
                t_max_x += t_delta_x;
                i += step_i;
            } else {
                t_max_y += t_delta_y;
                j += step_j;
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::{AreaSpec, DoorSpec, SolidSpec};

    fn area(rect: [f64; 4]) -> AreaSpec {
        AreaSpec {
            rect,
            repeat: 1,
            step: [0.0, 0.0],
        }
    }

    fn room() -> WorldSpec {
        WorldSpec {
            wall_height: 2.8,
            free: vec![area([0.0, 0.0, 4.0, 3.0])],
            solid: vec![],
            opening: vec![],
            door: vec![],
        }
    }

    #[test]
    fn single_room_has_four_concave_corners() {
        let w = World::build(&room()).unwrap();
        assert_eq!(w.walls.len(), 4);
        assert_eq!(w.edges.len(), 4);
        assert!(w.edges.iter().all(|e| e.shape == CornerShape::Concave));
        assert!(w.edges.iter().all(|e| e.kind == EdgeKind::Corner));
        // normals point inside
        let c = Vector2::new(2.0, 1.5);
        for wall in &w.walls {
            assert!((c - wall.start).dot(&wall.normal) > 0.0);
        }
        assert!(w.is_free(&c));
        assert!(!w.is_free(&Vector2::new(5.0, 1.0)));
    }

    #[test]
    fn column_door_and_opening_are_classified() {
        let mut spec = room();
        spec.free.push(area([0.0, 3.2, 4.0, 5.0]));
        spec.opening.push(area([1.0, 3.0, 1.9, 3.2]));
        spec.solid.push(SolidSpec {
            rect: [3.0, 1.0, 3.4, 1.4],
            repeat: 1,
            step: [0.0, 0.0],
            surface: Surface::Column,
        });
        spec.door.push(DoorSpec {
            rect: [4.0, 0.5, 4.1, 1.4],
            repeat: 1,
            step: [0.0, 0.0],
            leaf: Side::East,
            leaf_thickness: 0.04,
        });
        let w = World::build(&spec).unwrap();
        let (corners, doors) = w.edge_counts();
        // rooms: 4 + 4 corners, opening: 4 frames, column: 4 corners, door recess: 4 frames.
        assert_eq!(doors, 8, "door frames");
        assert_eq!(corners, 12, "corners");
        let convex = w
            .edges
            .iter()
            .filter(|e| e.shape == CornerShape::Convex)
            .count();
        assert_eq!(convex, 4 + 4 + 2); // column, opening, recess mouth
        assert!(w.walls.iter().any(|x| x.surface == Surface::Door));
    }

    #[test]
    fn cast_matches_analytic_distance() {
        let w = World::build(&room()).unwrap();
        let o = Vector2::new(1.0, 1.0);
        for k in 0..360 {
            let a = (k as f64 + 0.37).to_radians();
            let d = Vector2::new(a.cos(), a.sin());
            let h = w.cast(&o, &d, 100.0).unwrap();
            // analytic: distance to the box [0,4]×[0,3] from inside
            let tx = if d.x > 0.0 {
                (4.0 - o.x) / d.x
            } else {
                -o.x / d.x
            };
            let ty = if d.y > 0.0 {
                (3.0 - o.y) / d.y
            } else {
                -o.y / d.y
            };
            approx::assert_abs_diff_eq!(h.t, tx.min(ty), epsilon = 1e-9);
        }
    }

    #[test]
    fn bad_rectangles_are_rejected() {
        let mut spec = room();
        spec.free.push(area([1.0, 1.0, 0.0, 2.0]));
        assert!(matches!(
            World::build(&spec),
            Err(SimError::InvalidRectangle { index: 1, .. })
        ));
        let mut spec = room();
        spec.free[0].rect[0] = f64::NAN;
        assert!(World::build(&spec).is_err());
    }

    #[test]
    fn pinch_is_rejected() {
        let mut spec = room();
        spec.free.push(area([4.0, 3.0, 5.0, 4.0]));
        assert!(matches!(
            World::build(&spec),
            Err(SimError::DegenerateWorld(_))
        ));
    }
}
