//! Image formation: rendering the world as seen by a Tsai camera with a horizontal optical
//! axis, then blur, sensor noise and 8-bit quantisation.
//!
//! # Method
//! Every pixel back-projects (closed form, `cps_vision::camera::Camera::back_project`,
//! κ1 included) to a ray `(a, b, 1)` in the camera frame; its *azimuth* is `θ = −atan a`
//! (counter-clockwise from the optical axis) and its *slope* `s = −b / √(1 + a²)` (height
//! gained per metre of horizontal distance). These depend on the camera only and are
//! tabulated once per camera, at the pixels' column boundaries (azimuths) and row
//! boundaries (slopes).
//!
//! Walls are vertical and span floor to ceiling, so what a ray hits depends on its azimuth
//! alone: per image, the **visibility partition** of the azimuth range is computed exactly
//! (the visible wall can change only at the azimuth of a wall endpoint; one ray per interval
//! between consecutive endpoint azimuths names it). A pixel then covers the azimuth interval
//! between its column boundaries; each visible wall in it contributes in proportion to the
//! azimuth it spans (exact horizontal anti-aliasing: a vertical edge's column comes out with
//! sub-pixel accuracy), and within it the fractions of wall, floor and ceiling follow from
//! the slopes of the pixel's top and bottom boundaries at that distance.
//!
//! Shading is "wrapped" Lambertian, `albedo · (ambient + diffuse · (1 + n·l)/2)` with a
//! directional light `l`, so each of the four wall orientations has its own shade and every
//! corner shows an intensity step; a smooth value-noise texture (fixed in the world, so the
//! same wall looks the same from every step), a dark baseboard, darker door leaves, a floor
//! and a ceiling. Then a separable Gaussian blur and Gaussian noise.
//!
//! The blur is hand-written (separable, on `f32`, before quantisation) because it must act on
//! the linear intensities and keep edges exactly where they are; `image`'s blur works on the
//! quantised pixels.
//!
//! # Cost
//! The work per image is what the scene needs: one 2D ray cast per interval of the
//! visibility partition (tens per image, not one per pixel); per pixel, the intersection
//! with the one wall its span names, from that wall's constants computed once per image
//! (`start − c`, `end − start`, `(start − c) × (end − start)`, its length), and for the
//! common pixel that shows only that wall, only the floor or only the ceiling a direct path
//! without the coverage fractions; the texture's lattice hashes are tabulated once per
//! surface (`Lattice`), each wall's paint (albedo · light · per-wall variation) once per
//! wall; the blur runs as two passes along the rows (the vertical one accumulates whole
//! rows); noise and quantisation in one pass. No allocation per pixel: one intensity
//! buffer, one blur buffer and the image per image. Every shortcut performs the same
//! floating-point operations in the same order as the direct formulas, so the images are
//! bit-identical to those of the direct renderer (tests `blur_is_bit_identical_…`,
//! `cached_texture_is_bit_identical_…`, `inline_floor_and_rounding_…`; the default dataset's
//! files compare equal byte for byte). Figures: docs/performance.md.

use image::GrayImage;
use nalgebra::{Point2, Vector2};
use rand_chacha::ChaCha8Rng;

use cps_spmodel::{Location, normalize_angle};

use crate::camera::SimCamera;
use crate::rng::gauss;
use crate::scenario::{RenderSpec, Surface};
use crate::world::{World, intersect};

/// Per-camera ray tables (see the module docs).
#[derive(Debug, Clone)]
pub struct RayTables {
    w: usize,
    h: usize,
    /// Azimuth at column boundary i − ½ of row j: `az[j·(w+1) + i]`, decreasing in i.
    az: Vec<f64>,
    /// Slope at row boundary j − ½ of column i: `slope[j·w + i]`, decreasing in j.
    slope: Vec<f64>,
    /// (cos, sin) of the azimuth midway between the column boundaries of pixel (i, j).
    mid_dir: Vec<(f64, f64)>,
    /// Smallest and largest azimuth over the image.
    az_min: f64,
    az_max: f64,
}

impl RayTables {
    /// Tabulates the rays of `camera`.
    pub fn new(camera: &SimCamera) -> Self {
        let (w, h) = (
            camera.intrinsics.width as usize,
            camera.intrinsics.height as usize,
        );
        let ray = |u: f64, v: f64| {
            let d = camera.model.back_project(&Point2::new(u, v));
            (d.x / d.z, d.y / d.z)
        };
        let mut az = Vec::with_capacity((w + 1) * h);
        for j in 0..h {
            for i in 0..=w {
                let (a, _) = ray(i as f64 - 0.5, j as f64);
                az.push(-a.atan());
            }
        }
        let mut slope = Vec::with_capacity(w * (h + 1));
        for j in 0..=h {
            for i in 0..w {
                let (a, b) = ray(i as f64, j as f64 - 0.5);
                slope.push(-b / (1.0 + a * a).sqrt());
            }
        }
        let mut mid_dir = Vec::with_capacity(w * h);
        for j in 0..h {
            for i in 0..w {
                let m = 0.5 * (az[j * (w + 1) + i] + az[j * (w + 1) + i + 1]);
                mid_dir.push((m.cos(), m.sin()));
            }
        }
        let az_min = az.iter().copied().fold(f64::INFINITY, f64::min);
        let az_max = az.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        Self {
            w,
            h,
            az,
            slope,
            mid_dir,
            az_min,
            az_max,
        }
    }

    /// Horizontal field of view `[θ_min, θ_max]` (rad, relative to the optical axis).
    pub fn azimuth_range(&self) -> (f64, f64) {
        (self.az_min, self.az_max)
    }
}

/// An interval of relative azimuth and the wall visible in it.
#[derive(Debug, Clone, Copy)]
struct Span {
    a0: f64,
    a1: f64,
    wall: Option<usize>,
}

fn visibility_partition(
    world: &World,
    c: &Vector2<f64>,
    heading: f64,
    lo: f64,
    hi: f64,
) -> Vec<Span> {
    let mut angles: Vec<f64> = Vec::with_capacity(world.edges.len() + 2);
    angles.push(lo);
    angles.push(hi);
    for e in &world.edges {
        let d = e.position - c;
        if d.norm_squared() < 1e-18 {
            continue;
        }
        let rel = normalize_angle(d.y.atan2(d.x) - heading);
        if rel > lo && rel < hi {
            angles.push(rel);
        }
    }
    angles.sort_unstable_by(f64::total_cmp);
    angles.dedup_by(|a, b| (*a - *b).abs() < 1e-12);
    let mut spans: Vec<Span> = Vec::with_capacity(angles.len());
    for pair in angles.windows(2) {
        let (a0, a1) = (pair[0], pair[1]);
        let mid = 0.5 * (a0 + a1);
        let (s, co) = (heading + mid).sin_cos();
        let wall = world.cast(c, &Vector2::new(co, s), 1e6).map(|h| h.wall);
        match spans.last_mut() {
            Some(last) if last.wall == wall => last.a1 = a1,
            _ => spans.push(Span { a0, a1, wall }),
        }
    }
    spans
}

/// `x.floor()` without the library call (x86-64 without SSE4.1 has no rounding
/// instruction): the same value for every |x| < 2⁵², and `f64::floor` beyond.
#[inline(always)]
fn floor(x: f64) -> f64 {
    if x.abs() < 4_503_599_627_370_496.0 {
        let t = x as i64 as f64; // truncation, exact in this range
        if t > x { t - 1.0 } else { t }
    } else {
        x.floor()
    }
}

/// `v.round().clamp(0.0, 255.0) as u8` (round half away from zero) without the library call.
#[inline(always)]
fn round_to_u8(v: f64) -> u8 {
    if v >= 255.0 {
        255
    } else if v > 0.0 {
        let t = v as u32; // truncation
        let f = v - f64::from(t);
        (t + u32::from(f >= 0.5)) as u8
    } else {
        0
    }
}

/// Deterministic hash of lattice coordinates to [−1, 1].
#[inline]
fn hash(ix: i64, iy: i64, salt: u64) -> f64 {
    let mut z = (ix as u64)
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add((iy as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F))
        .wrapping_add(salt.wrapping_mul(0x1656_67B1_9E37_79F9));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
}

/// Smooth value noise in [−1, 1] (bilinear with smoothstep weights).
#[inline]
fn value_noise(x: f64, y: f64, salt: u64) -> f64 {
    let (fx, fy) = (x.floor(), y.floor());
    let (tx, ty) = (x - fx, y - fy);
    let (sx, sy) = (tx * tx * (3.0 - 2.0 * tx), ty * ty * (3.0 - 2.0 * ty));
    let (ix, iy) = (fx as i64, fy as i64);
    let a = hash(ix, iy, salt);
    let b = hash(ix + 1, iy, salt);
    let c = hash(ix, iy + 1, salt);
    let d = hash(ix + 1, iy + 1, salt);
    let top = a + (b - a) * sx;
    let bot = c + (d - c) * sx;
    top + (bot - top) * sy
}

/// Two octaves of value noise, about [−1, 1].
#[inline]
fn texture(x: f64, y: f64, salt: u64) -> f64 {
    0.65 * value_noise(x * 2.5, y * 2.5, salt) + 0.35 * value_noise(x * 9.0, y * 9.0, salt ^ 0x5A5A)
}

/// The value-noise lattice of one surface and octave: the hashes of the lattice points
/// over the surface's extent, computed once (a point outside falls back to [`hash`], so
/// the result is exactly [`value_noise`]'s).
#[derive(Debug, Clone)]
struct Lattice {
    salt: u64,
    ix0: i64,
    iy0: i64,
    nx: usize,
    ny: usize,
    v: Vec<f64>,
}

impl Lattice {
    /// The lattice of `salt` covering `[x0, x1] × [y0, y1]` (lattice units).
    fn new(salt: u64, x0: f64, x1: f64, y0: f64, y1: f64) -> Self {
        let (ix0, iy0) = (x0.floor() as i64 - 1, y0.floor() as i64 - 1);
        let (ix1, iy1) = (x1.ceil() as i64 + 2, y1.ceil() as i64 + 2);
        let (nx, ny) = ((ix1 - ix0) as usize, (iy1 - iy0) as usize);
        let mut v = Vec::with_capacity(nx * ny);
        for iy in iy0..iy1 {
            for ix in ix0..ix1 {
                v.push(hash(ix, iy, salt));
            }
        }
        Self {
            salt,
            ix0,
            iy0,
            nx,
            ny,
            v,
        }
    }

    #[inline(always)]
    fn get(&self, ix: i64, iy: i64) -> f64 {
        let (a, b) = (ix.wrapping_sub(self.ix0), iy.wrapping_sub(self.iy0));
        if (a as u64) < self.nx as u64 && (b as u64) < self.ny as u64 {
            self.v[b as usize * self.nx + a as usize]
        } else {
            hash(ix, iy, self.salt)
        }
    }

    /// [`value_noise`] at `(x, y)` with this lattice's salt.
    #[inline(always)]
    fn noise(&self, x: f64, y: f64) -> f64 {
        let (fx, fy) = (floor(x), floor(y));
        let (tx, ty) = (x - fx, y - fy);
        let (sx, sy) = (tx * tx * (3.0 - 2.0 * tx), ty * ty * (3.0 - 2.0 * ty));
        let (ix, iy) = (fx as i64, fy as i64);
        let a = self.get(ix, iy);
        let b = self.get(ix + 1, iy);
        let c = self.get(ix, iy + 1);
        let d = self.get(ix + 1, iy + 1);
        let top = a + (b - a) * sx;
        let bot = c + (d - c) * sx;
        top + (bot - top) * sy
    }
}

/// The two octaves of [`texture`] of one surface.
#[derive(Debug, Clone)]
struct Texture([Lattice; 2]);

impl Texture {
    /// The texture of `salt` over `[x0, x1] × [y0, y1]` (m).
    fn new(salt: u64, x0: f64, x1: f64, y0: f64, y1: f64) -> Self {
        Self([
            Lattice::new(salt, 2.5 * x0, 2.5 * x1, 2.5 * y0, 2.5 * y1),
            Lattice::new(salt ^ 0x5A5A, 9.0 * x0, 9.0 * x1, 9.0 * y0, 9.0 * y1),
        ])
    }

    /// [`texture`] at `(x, y)`.
    #[inline(always)]
    fn at(&self, x: f64, y: f64) -> f64 {
        0.65 * self.0[0].noise(x * 2.5, y * 2.5) + 0.35 * self.0[1].noise(x * 9.0, y * 9.0)
    }
}

/// Shading of the world's surfaces.
#[derive(Debug, Clone)]
pub(crate) struct Shader {
    spec: RenderSpec,
    light: Vector2<f64>,
    wall_height: f64,
    /// Per wall: `albedo · light · (1 + 0.03·hash(id))`, its light, its texture.
    walls: Vec<(f64, f64, Texture)>,
    floor: Texture,
    ceiling: Texture,
}

impl Shader {
    pub(crate) fn new(spec: &RenderSpec, world: &World) -> Self {
        let a = spec.light_azimuth_deg.to_radians();
        let light = Vector2::new(a.cos(), a.sin());
        let h = world.wall_height;
        let walls = world
            .walls
            .iter()
            .map(|w| {
                let albedo = match w.surface {
                    Surface::Wall => spec.wall_albedo,
                    Surface::Door => spec.door_albedo,
                    Surface::Column => spec.column_albedo,
                };
                let l = spec.ambient + spec.diffuse * 0.5 * (1.0 + w.normal.dot(&light));
                let mut i = albedo * l;
                // Per-wall variation of paint (±3 %), fixed by the wall's identity.
                i *= 1.0 + 0.03 * hash(w.id as i64, 7, 11);
                (i, l, Texture::new(w.id as u64 + 1, 0.0, w.length(), 0.0, h))
            })
            .collect();
        let [x0, y0, x1, y1] = world.bounds;
        Self {
            spec: spec.clone(),
            light,
            wall_height: h,
            walls,
            floor: Texture::new(0xF100, x0, x1, y0, y1),
            ceiling: Texture::new(0xCE11, x0, x1, y0, y1),
        }
    }

    /// Intensity of wall `id` (normal `n`, material `surface`) at abscissa `s`, height `z`.
    #[inline]
    pub(crate) fn wall(
        &self,
        id: usize,
        n: &Vector2<f64>,
        surface: Surface,
        s: f64,
        z: f64,
    ) -> f64 {
        let sp = &self.spec;
        let (mut i, light) = match self.walls.get(id) {
            Some((i, l, _)) => (*i, *l),
            None => {
                let albedo = match surface {
                    Surface::Wall => sp.wall_albedo,
                    Surface::Door => sp.door_albedo,
                    Surface::Column => sp.column_albedo,
                };
                let light = sp.ambient + sp.diffuse * 0.5 * (1.0 + n.dot(&self.light));
                let i = albedo * light * (1.0 + 0.03 * hash(id as i64, 7, 11));
                (i, light)
            }
        };
        if sp.texture_amplitude > 0.0 {
            let t = match self.walls.get(id) {
                Some((_, _, tex)) => tex.at(s, z),
                None => texture(s, z, id as u64 + 1),
            };
            i *= 1.0 + sp.texture_amplitude * t;
        }
        if z < 0.08 {
            i *= 0.55; // baseboard
        } else if surface == Surface::Door && z > 2.05 && z < self.wall_height {
            i = sp.wall_albedo * light * 0.9; // panel above the door leaf
        }
        i
    }

    #[inline]
    pub(crate) fn floor(&self, p: &Vector2<f64>) -> f64 {
        let sp = &self.spec;
        let mut i = sp.floor_albedo * (sp.ambient + 0.5 * sp.diffuse);
        if sp.texture_amplitude > 0.0 {
            i *= 1.0 + 2.0 * sp.texture_amplitude * self.floor.at(p.x, p.y);
        }
        i
    }

    #[inline]
    pub(crate) fn ceiling(&self, p: &Vector2<f64>) -> f64 {
        let sp = &self.spec;
        let mut i = sp.ceiling_albedo * (sp.ambient + 0.3 * sp.diffuse);
        if sp.texture_amplitude > 0.0 {
            i *= 1.0 + sp.texture_amplitude * self.ceiling.at(p.x, p.y);
        }
        i
    }
}

fn overlap(a0: f64, a1: f64, b0: f64, b1: f64) -> f64 {
    (a1.min(b1) - a0.max(b0)).max(0.0)
}

/// Renders the noise-free, unblurred intensities (0..1, row-major) of `camera` with the
/// robot at `x_wr`.
pub(crate) fn render_intensity(
    world: &World,
    shader: &Shader,
    camera: &SimCamera,
    tables: &RayTables,
    x_wr: &Location,
) -> Vec<f32> {
    let x_wc = camera.x_wc(x_wr);
    let c = x_wc.translation();
    let heading = x_wc.phi;
    let h_cam = camera.height;
    let wall_h = world.wall_height;
    let spans = visibility_partition(
        world,
        &c,
        heading,
        tables.az_min - 1e-6,
        tables.az_max + 1e-6,
    );
    let (w, h) = (tables.w, tables.h);
    let mut out = vec![0.0f32; w * h];
    if w == 0 {
        return out;
    }
    let (hs, hc) = heading.sin_cos();
    let fast: Vec<Option<SpanWall>> = spans
        .iter()
        .map(|sp| sp.wall.map(|wi| SpanWall::new(&world.walls[wi], &c)))
        .collect();
    for j in 0..h {
        let az_row = &tables.az[j * (w + 1)..(j + 1) * (w + 1)];
        let s_top_row = &tables.slope[j * w..(j + 1) * w];
        let s_bot_row = &tables.slope[(j + 1) * w..(j + 2) * w];
        let row = &mut out[j * w..(j + 1) * w];
        // Spans are sorted by azimuth and columns go from large to small azimuth, so the
        // first span reaching past a pixel's lower boundary only moves down along the row.
        let mut first = spans.partition_point(|sp| sp.a1 <= az_row[1]);
        for i in 0..w {
            let (hi, lo) = (az_row[i], az_row[i + 1]);
            let width = hi - lo;
            let (s_top, s_bot) = (s_top_row[i], s_bot_row[i]);
            while first > 0 && spans[first - 1].a1 > lo {
                first -= 1;
            }
            while first < spans.len() && spans[first].a1 <= lo {
                first += 1;
            }
            // The common case, a pixel inside one wall's span showing only that wall, only
            // the floor or only the ceiling: the same arithmetic as `sample`, with the wall's
            // constants hoisted out of the loop.
            if let (Some(sp), Some(Some(f))) = (spans.get(first), fast.get(first))
                && sp.a0 <= lo
                && sp.a1 >= hi
                && width > 0.0
            {
                let (mc, ms) = tables.mid_dir[j * w + i];
                let d = Vector2::new(hc * mc - hs * ms, hs * mc + hc * ms);
                if let Some(v) = f.shade(shader, &c, &d, h_cam, wall_h, s_top, s_bot) {
                    row[i] = v as f32;
                    continue;
                }
            }
            let mut k = first;
            let mut acc = 0.0;
            while k < spans.len() && spans[k].a0 < hi {
                let sp = spans[k];
                let p0 = sp.a0.max(lo);
                let p1 = sp.a1.min(hi);
                let frac = if width > 0.0 { (p1 - p0) / width } else { 1.0 };
                if frac > 0.0 {
                    let d = if sp.a0 <= lo && sp.a1 >= hi {
                        // the whole pixel: the tabulated mid-azimuth direction, rotated
                        let (mc, ms) = tables.mid_dir[j * w + i];
                        Vector2::new(hc * mc - hs * ms, hs * mc + hc * ms)
                    } else {
                        let (sn, cs) = (heading + 0.5 * (p0 + p1)).sin_cos();
                        Vector2::new(cs, sn)
                    };
                    acc +=
                        frac * sample(world, shader, sp.wall, &c, &d, h_cam, wall_h, s_top, s_bot);
                }
                k += 1;
            }
            row[i] = acc as f32;
        }
    }
    out
}

/// The constants of a span's wall seen from the camera at `c` (see [`intersect`]).
#[derive(Debug, Clone, Copy)]
struct SpanWall {
    id: usize,
    surface: Surface,
    normal: Vector2<f64>,
    /// `end − start`.
    e: Vector2<f64>,
    /// `start − c`.
    q: Vector2<f64>,
    /// `q × e`, the numerator of the ray parameter.
    num_t: f64,
    /// `|e|`.
    length: f64,
}

impl SpanWall {
    fn new(w: &crate::world::Wall, c: &Vector2<f64>) -> Self {
        let e = w.end - w.start;
        let q = w.start - c;
        Self {
            id: w.id,
            surface: w.surface,
            normal: w.normal,
            e,
            q,
            num_t: q.x * e.y - q.y * e.x,
            length: e.norm(),
        }
    }

    /// What [`sample`] gives for the ray `c + t d` through a pixel (slopes `s_top`, `s_bot`)
    /// that shows only this wall, only the floor or only the ceiling — bit for bit, the same
    /// operations in the same order; `None` otherwise (the caller then uses [`sample`]).
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn shade(
        &self,
        shader: &Shader,
        c: &Vector2<f64>,
        d: &Vector2<f64>,
        h_cam: f64,
        wall_h: f64,
        s_top: f64,
        s_bot: f64,
    ) -> Option<f64> {
        // `intersect`
        if d.dot(&self.normal) >= 0.0 {
            return None;
        }
        let denom = d.x * self.e.y - d.y * self.e.x;
        if denom.abs() < 1e-15 {
            return None;
        }
        let t = self.num_t / denom;
        let u = (self.q.x * d.y - self.q.y * d.x) / denom;
        if !(t >= 0.0 && (-1e-12..=1.0 + 1e-12).contains(&u)) {
            return None;
        }
        let s = u.clamp(0.0, 1.0) * self.length;
        let z_top = h_cam + s_top * t;
        let z_bot = h_cam + s_bot * t;
        let span = z_top - z_bot;
        if span.is_nan() || span < 1e-12 {
            return None; // `sample` would floor the span at 1e-12
        }
        let s_mid = 0.5 * (s_top + s_bot);
        if z_bot >= 0.0 && z_top <= wall_h {
            let zm = 0.5 * (z_bot.max(0.0) + z_top.min(wall_h));
            Some(shader.wall(self.id, &self.normal, self.surface, s, zm))
        } else if z_top <= 0.0 {
            let tf = if s_mid < -1e-9 {
                (h_cam / -s_mid).min(t)
            } else {
                t
            };
            Some(shader.floor(&(c + d * tf)))
        } else if z_bot >= wall_h {
            let tc = if s_mid > 1e-9 {
                ((wall_h - h_cam) / s_mid).min(t)
            } else {
                t
            };
            Some(shader.ceiling(&(c + d * tc)))
        } else {
            None
        }
    }
}

#[allow(clippy::too_many_arguments)]
#[inline]
fn sample(
    world: &World,
    shader: &Shader,
    wall: Option<usize>,
    c: &Vector2<f64>,
    d: &Vector2<f64>,
    h_cam: f64,
    wall_h: f64,
    s_top: f64,
    s_bot: f64,
) -> f64 {
    let hit = wall.and_then(|wi| {
        let w = &world.walls[wi];
        intersect(w, c, d).map(|(t, s)| (w, t, s))
    });
    let (dist, wall_part) = match hit {
        Some((w, t, s)) => (t, Some((w, s))),
        None => match world.cast(c, d, 1e6) {
            Some(hh) => (hh.t, Some((&world.walls[hh.wall], hh.s))),
            None => (1e6, None),
        },
    };
    let z_top = h_cam + s_top * dist;
    let z_bot = h_cam + s_bot * dist;
    let span = (z_top - z_bot).max(1e-12);
    let f_wall = overlap(z_bot, z_top, 0.0, wall_h) / span;
    let f_floor = overlap(z_bot, z_top, f64::NEG_INFINITY, 0.0) / span;
    let f_ceil = (1.0 - f_wall - f_floor).max(0.0);
    let mut acc = 0.0;
    if f_wall > 0.0 {
        if let Some((w, s)) = wall_part {
            let zm = 0.5 * (z_bot.max(0.0) + z_top.min(wall_h));
            acc += f_wall * shader.wall(w.id, &w.normal, w.surface, s, zm);
        } else {
            acc += f_wall * 0.5;
        }
    }
    let s_mid = 0.5 * (s_top + s_bot);
    if f_floor > 0.0 {
        let t = if s_mid < -1e-9 {
            (h_cam / -s_mid).min(dist)
        } else {
            dist
        };
        acc += f_floor * shader.floor(&(c + d * t));
    }
    if f_ceil > 0.0 {
        let t = if s_mid > 1e-9 {
            ((wall_h - h_cam) / s_mid).min(dist)
        } else {
            dist
        };
        acc += f_ceil * shader.ceiling(&(c + d * t));
    }
    acc
}

/// The normalised Gaussian kernel of σ `sigma` (pixels), radius `⌈3σ⌉`.
fn gaussian_kernel(sigma: f64) -> Vec<f32> {
    let r = (3.0 * sigma).ceil() as isize;
    let mut k: Vec<f32> = (-r..=r)
        .map(|x| (-(x * x) as f64 / (2.0 * sigma * sigma)).exp() as f32)
        .collect();
    let sum: f32 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= sum);
    k
}

/// Separable Gaussian blur of a row-major `w × h` buffer (edges clamped).
///
/// Both passes run along the rows (the vertical one accumulates whole rows, so it reads
/// memory in order and vectorises); each output pixel is `Σₜ kₜ·xₜ` summed in the kernel's
/// order, starting from 0, exactly as the direct formula.
pub(crate) fn blur(buf: &mut [f32], w: usize, h: usize, sigma: f64) {
    if sigma <= 0.0 || w == 0 || h == 0 {
        return;
    }
    let k = gaussian_kernel(sigma);
    let r = (k.len() / 2) as isize;
    let mut tmp = vec![0.0f32; w * h];
    for (row, out) in buf.chunks_exact(w).zip(tmp.chunks_exact_mut(w)) {
        horizontal(row, out, &k, r);
    }
    let clamp_row = |j: isize| j.clamp(0, h as isize - 1) as usize;
    for (j, out) in buf.chunks_exact_mut(w).enumerate() {
        out.fill(0.0);
        for (t, &kv) in k.iter().enumerate() {
            let jj = clamp_row(j as isize + t as isize - r);
            let src = &tmp[jj * w..(jj + 1) * w];
            for (o, &x) in out.iter_mut().zip(src) {
                *o += kv * x;
            }
        }
    }
}

/// One row of the horizontal pass: clamped at the ends, direct in the interior.
fn horizontal(row: &[f32], out: &mut [f32], k: &[f32], r: isize) {
    let w = row.len() as isize;
    let clamped = |i: isize| {
        let mut a = 0.0;
        for (t, kv) in k.iter().enumerate() {
            let ii = (i + t as isize - r).clamp(0, w - 1) as usize;
            a += kv * row[ii];
        }
        a
    };
    let (lo, hi) = (r.min(w), (w - r).max(r.min(w)));
    for i in 0..lo {
        out[i as usize] = clamped(i);
    }
    let n = k.len();
    for (o, win) in out[lo as usize..hi as usize].iter_mut().zip(row.windows(n)) {
        let mut a = 0.0;
        for (kv, x) in k.iter().zip(win) {
            a += kv * x;
        }
        *o = a;
    }
    for i in hi..w {
        out[i as usize] = clamped(i);
    }
}

/// Adds Gaussian noise of σ `noise_sigma` grey levels and quantises to 8 bits.
pub(crate) fn to_gray(
    buf: &[f32],
    w: usize,
    h: usize,
    noise_sigma: f64,
    rng: &mut ChaCha8Rng,
) -> GrayImage {
    let data: Vec<u8> = buf
        .iter()
        .map(|&v| {
            let mut g = f64::from(v) * 255.0;
            if noise_sigma > 0.0 {
                g += noise_sigma * gauss(rng);
            }
            round_to_u8(g)
        })
        .collect();
    GrayImage::from_raw(w as u32, h as u32, data)
        .unwrap_or_else(|| GrayImage::new(w as u32, h as u32))
}

/// Renders a complete 8-bit image: intensities, blur, noise.
pub(crate) fn render_image(
    world: &World,
    shader: &Shader,
    spec: &RenderSpec,
    camera: &SimCamera,
    tables: &RayTables,
    x_wr: &Location,
    rng: &mut ChaCha8Rng,
) -> GrayImage {
    let mut buf = render_intensity(world, shader, camera, tables, x_wr);
    blur(&mut buf, tables.w, tables.h, spec.blur_sigma);
    to_gray(&buf, tables.w, tables.h, spec.noise_sigma, rng)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiment::visible_edges;
    use crate::rng::{Stream, gauss, rng_for};
    use crate::scenario::Scenario;
    use crate::trajectory;

    struct Setup {
        sc: Scenario,
        world: World,
        cam: SimCamera,
        tables: RayTables,
        truths: Vec<Location>,
    }

    fn setup() -> Setup {
        let sc = Scenario::cps_lab().unwrap();
        let world = World::build(&sc.world).unwrap();
        let rig = sc.cameras.clone().unwrap();
        let mount = rig.cameras.iter().find(|c| c.name == "central").unwrap();
        let cam = SimCamera::new(mount, &rig.intrinsics).unwrap();
        let tables = RayTables::new(&cam);
        let traj = trajectory::build(&sc.trajectory, &sc.odometry, &world, 3).unwrap();
        let truths = traj.steps.iter().step_by(9).map(|s| s.truth).collect();
        Setup {
            sc,
            world,
            cam,
            tables,
            truths,
        }
    }

    /// The column where the camera model puts a vertical line of azimuth `theta` (camera
    /// frame, rad) on image row `v`: bisection on the back-projected azimuth.
    fn predicted_column(cam: &SimCamera, v: f64, theta: f64) -> f64 {
        let az = |u: f64| {
            let d = cam.model.back_project(&Point2::new(u, v));
            -(d.x / d.z).atan()
        };
        let (mut lo, mut hi) = (-0.5, f64::from(cam.intrinsics.width) - 0.5);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if az(mid) > theta { lo = mid } else { hi = mid }
        }
        0.5 * (lo + hi)
    }

    /// Measures the edge positions (sub-pixel, from the area under the step) at row `v`;
    /// returns (predicted, measured) pairs for the clean, isolated edges.
    fn measure(s: &Setup, spec: &RenderSpec, half: i64) -> Vec<(f64, f64)> {
        let shader = Shader::new(spec, &s.world);
        let (w, h) = s.cam.size();
        let (w, h) = (w as usize, h as usize);
        let v = 255usize;
        let mut out = Vec::new();
        for x_wr in &s.truths {
            let mut buf = render_intensity(&s.world, &shader, &s.cam, &s.tables, x_wr);
            blur(&mut buf, w, h, spec.blur_sigma);
            let row = &buf[v * w..(v + 1) * w];
            let x_wc = s.cam.x_wc(x_wr);
            let vis = visible_edges(&s.world, &s.cam, x_wr);
            let cols: Vec<f64> = vis
                .iter()
                .map(|e| {
                    let q = x_wc.inverse_transform_point(&s.world.edges[e.edge].position);
                    predicted_column(&s.cam, v as f64, q.y.atan2(q.x))
                })
                .collect();
            for (k, &u) in cols.iter().enumerate() {
                let isolated = cols
                    .iter()
                    .enumerate()
                    .all(|(m, &o)| m == k || (o - u).abs() > (2 * half + 2) as f64);
                let c = u.round() as i64;
                let (il, ir) = (c - half, c + half);
                if !isolated || il < 1 || ir as usize + 1 >= w {
                    continue;
                }
                let (il, ir) = (il as usize, ir as usize);
                let (vl, vr) = (f64::from(row[il]), f64::from(row[ir]));
                let flat = (f64::from(row[il - 1]) - vl).abs() < 1e-4
                    && (f64::from(row[ir + 1]) - vr).abs() < 1e-4;
                if !flat || (vl - vr).abs() < 0.02 {
                    continue;
                }
                let area: f64 = (il + 1..ir)
                    .map(|i| (f64::from(row[i]) - vr) / (vl - vr))
                    .sum();
                out.push((u, il as f64 + 0.5 + area));
            }
        }
        out
    }

    #[test]
    fn vertical_edges_fall_at_the_predicted_column() {
        let s = setup();
        for blur_sigma in [0.0, 0.7] {
            let spec = RenderSpec {
                texture_amplitude: 0.0,
                noise_sigma: 0.0,
                blur_sigma,
                ..s.sc.render.clone()
            };
            let half = if blur_sigma > 0.0 { 5 } else { 2 };
            let pairs = measure(&s, &spec, half);
            assert!(pairs.len() >= 15, "only {} edges measured", pairs.len());
            let worst = pairs
                .iter()
                .map(|(p, m)| (p - m).abs())
                .fold(0.0f64, f64::max);
            println!(
                "blur {blur_sigma}: {} edges, worst |Δu| = {worst:.4} px",
                pairs.len()
            );
            assert!(worst < 0.1, "worst column error {worst} px");
        }
    }

    /// The direct formula of the separable blur (each tap clamped), for comparison.
    fn blur_direct(buf: &mut [f32], w: usize, h: usize, sigma: f64) {
        let k = gaussian_kernel(sigma);
        let r = (k.len() / 2) as isize;
        let mut tmp = vec![0.0f32; w * h];
        for j in 0..h {
            for i in 0..w {
                let mut a = 0.0;
                for (t, kv) in k.iter().enumerate() {
                    let ii = (i as isize + t as isize - r).clamp(0, w as isize - 1) as usize;
                    a += kv * buf[j * w + ii];
                }
                tmp[j * w + i] = a;
            }
        }
        for j in 0..h {
            for i in 0..w {
                let mut a = 0.0;
                for (t, kv) in k.iter().enumerate() {
                    let jj = (j as isize + t as isize - r).clamp(0, h as isize - 1) as usize;
                    a += kv * tmp[jj * w + i];
                }
                buf[j * w + i] = a;
            }
        }
    }

    #[test]
    fn blur_is_bit_identical_to_the_direct_formula() {
        let mut rng = rng_for(3, Stream::Camera, 0);
        for (w, h, sigma) in [
            (37, 23, 0.7),
            (5, 4, 0.7),
            (3, 9, 1.5),
            (64, 2, 2.0),
            (1, 1, 0.7),
        ] {
            let src: Vec<f32> = (0..w * h).map(|_| gauss(&mut rng) as f32).collect();
            let (mut a, mut b) = (src.clone(), src);
            blur(&mut a, w, h, sigma);
            blur_direct(&mut b, w, h, sigma);
            assert!(
                a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()),
                "{w}×{h}, σ {sigma}"
            );
        }
    }

    #[test]
    fn cached_texture_is_bit_identical_to_the_hashed_one() {
        let s = setup();
        let shader = Shader::new(&s.sc.render, &s.world);
        let mut rng = rng_for(4, Stream::Camera, 1);
        let [x0, y0, x1, y1] = s.world.bounds;
        use rand::Rng;
        for _ in 0..20_000 {
            // Inside the surfaces and (a margin) outside their lattices.
            let x = rng.random_range(x0 - 3.0..x1 + 3.0);
            let y = rng.random_range(y0 - 3.0..y1 + 3.0);
            assert_eq!(
                shader.floor.at(x, y).to_bits(),
                texture(x, y, 0xF100).to_bits()
            );
            assert_eq!(
                shader.ceiling.at(x, y).to_bits(),
                texture(x, y, 0xCE11).to_bits()
            );
            let id = rng.random_range(0..s.world.walls.len());
            let (sx, z) = (rng.random_range(-1.0..12.0), rng.random_range(-0.5..3.5));
            assert_eq!(
                shader.walls[id].2.at(sx, z).to_bits(),
                texture(sx, z, id as u64 + 1).to_bits()
            );
        }
    }

    #[test]
    #[allow(clippy::float_cmp)] // exact equality is what is tested
    fn inline_floor_and_rounding_equal_the_library_ones() {
        let mut rng = rng_for(9, Stream::Camera, 2);
        use rand::Rng;
        let special = [
            0.0, -0.0, 0.5, -0.5, 1.5, 2.5, 254.5, 255.0, 255.5, -3.0, 1e300, -1e300,
        ];
        let random = (0..100_000).map(|k| match k % 3 {
            0 => rng.random_range(-300.0..300.0),
            1 => rng.random_range(-1e6..1e6),
            _ => (rng.random_range(-600i32..600) as f64) * 0.5,
        });
        for v in special.into_iter().chain(random) {
            assert_eq!(floor(v), v.floor(), "{v}");
            assert_eq!(round_to_u8(v), v.round().clamp(0.0, 255.0) as u8, "{v}");
        }
        assert_eq!(
            round_to_u8(f64::NAN),
            f64::NAN.round().clamp(0.0, 255.0) as u8
        );
    }

    #[test]
    fn image_noise_has_the_configured_sigma() {
        let s = setup();
        let spec = s.sc.render.clone();
        let shader = Shader::new(&spec, &s.world);
        let (w, h) = s.cam.size();
        let (w, h) = (w as usize, h as usize);
        let mut buf = render_intensity(&s.world, &shader, &s.cam, &s.tables, &s.truths[1]);
        blur(&mut buf, w, h, spec.blur_sigma);
        let mut rng = rng_for(5, Stream::Camera, 0);
        let noisy = to_gray(&buf, w, h, spec.noise_sigma, &mut rng);
        let (mut n, mut sum, mut sum2) = (0usize, 0.0, 0.0);
        for (p, &v) in noisy.as_raw().iter().zip(&buf) {
            let clean = f64::from(v) * 255.0;
            if !(10.0..245.0).contains(&clean) {
                continue;
            }
            let d = f64::from(*p) - clean;
            n += 1;
            sum += d;
            sum2 += d * d;
        }
        let mean = sum / n as f64;
        let var = sum2 / n as f64 - mean * mean;
        // quantisation adds 1/12 grey level²
        let expect = spec.noise_sigma.powi(2) + 1.0 / 12.0;
        println!("image noise: n = {n}, mean {mean:.4}, var {var:.4} (expected {expect:.4})");
        assert!(mean.abs() < 0.02, "mean {mean}");
        assert!((var / expect - 1.0).abs() < 0.03, "var {var} vs {expect}");
    }
}
