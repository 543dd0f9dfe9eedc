//! The synthetic scene: geometry, materials and ray casting.
//!
//! World frame: y up, ground at y = 0. Static geometry is boxes (yawed about y) and spheres,
//! indexed in a uniform grid over the ground plane ([`GRID_CELL_M`]) and traversed by a 2-D DDA,
//! so a ray tests only the few objects in the cells it crosses. The ground (and indoors the
//! ceiling) are analytic planes. Dynamic objects (pedestrians, cars, a leading truck) are boxes
//! with a pose per time, tested against every ray.
//!
//! Materials are procedural, sampled with the footprint of the ray so that they are
//! band-limited ([`super::noise`]). Every object carries the challenge label its pixels get
//! (low-texture and repetitive-texture surfaces, dynamic objects).

use super::noise::{self, fbm2, fbm3, filtered_lines, hash2, hash32, unit};
use nalgebra::Vector3;

/// Side of a grid cell over the ground plane, m.
pub const GRID_CELL_M: f32 = 8.0;
/// Farthest distance a ray looks, m.
pub const MAX_RAY_M: f32 = 400.0;

/// f32 3-vector.
pub type V3 = Vector3<f32>;

/// Per-pixel challenge labels written to `challenge/`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, serde::Serialize)]
#[repr(u8)]
pub enum Label {
    /// No challenge.
    None = 0,
    /// A moving object (pedestrian, car, truck).
    Dynamic = 1,
    /// The robot's own shadow on the ground.
    Shadow = 2,
    /// A wet / polished floor mirroring the scene (the texture seen is not at the floor's depth).
    Reflection = 3,
    /// A specular glare spot that moves with the viewing angle.
    Glare = 4,
    /// Lens flare or sun glare (image-space streaks, halo and ghosts).
    Flare = 5,
    /// A low-texture surface.
    LowTexture = 6,
    /// A repetitive-texture surface.
    Repetitive = 7,
}

/// Names of the labels, index = value.
pub const LABEL_NAMES: [&str; 8] = [
    "none",
    "dynamic",
    "shadow",
    "reflection",
    "glare",
    "flare",
    "low_texture",
    "repetitive",
];

/// Surface materials.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Material {
    /// Street asphalt: grain, patches, cracks.
    Asphalt,
    /// Indoor floor tiles (polished).
    FloorTiles,
    /// Ceiling panels with lamps.
    Ceiling,
    /// Bricks with mortar and per-brick tone.
    Brick(u32),
    /// Plaster / concrete with stains.
    Plaster(u32),
    /// A poster of random shapes.
    Poster(u32),
    /// Tree crown (3-D noise).
    Foliage(u32),
    /// Tree bark.
    Bark(u32),
    /// Car or truck body with windows.
    Vehicle(u32),
    /// Clothing of a pedestrian.
    Clothing(u32),
    /// Wood / crates.
    Wood(u32),
    /// Plain paint with almost no texture (challenge).
    LowTexture(u32),
    /// A perfectly periodic pattern (challenge).
    Repetitive(u32),
}

/// A box yawed about the world y axis.
#[derive(Clone, Copy, Debug)]
pub struct BoxShape {
    /// Centre, m.
    pub center: V3,
    /// Half extents along the box's local x, y, z, m.
    pub half: V3,
    /// cos and sin of the yaw (local z = (sin, 0, cos) in the world).
    pub cos_sin: (f32, f32),
}

impl BoxShape {
    /// A box with yaw `yaw` (rad).
    pub fn new(center: V3, half: V3, yaw: f32) -> Self {
        Self {
            center,
            half,
            cos_sin: (yaw.cos(), yaw.sin()),
        }
    }

    fn local_of(&self, v: &V3) -> V3 {
        let (c, s) = self.cos_sin;
        // local x = (c, 0, -s), local z = (s, 0, c).
        V3::new(c * v.x - s * v.z, v.y, s * v.x + c * v.z)
    }

    fn world_of(&self, v: &V3) -> V3 {
        let (c, s) = self.cos_sin;
        V3::new(c * v.x + s * v.z, v.y, -s * v.x + c * v.z)
    }

    /// Nearest entry t > t_min of the ray, with local hit data (face axis, sign).
    pub fn intersect(&self, o: &V3, d: &V3, t_min: f32) -> Option<(f32, usize, f32)> {
        // Bounding-sphere rejection first (most candidates miss).
        let oc = o - self.center;
        let r2 = self.half.norm_squared();
        let b = oc.dot(d);
        if oc.norm_squared() - b * b > r2 && oc.norm_squared() > r2 {
            return None;
        }
        let lo = self.local_of(&(o - self.center));
        let ld = self.local_of(d);
        let mut t0 = f32::NEG_INFINITY;
        let mut t1 = f32::INFINITY;
        let mut axis = 0;
        let mut sign = 1.0;
        for k in 0..3 {
            if ld[k].abs() < 1e-12 {
                if lo[k].abs() > self.half[k] {
                    return None;
                }
                continue;
            }
            let inv = 1.0 / ld[k];
            let mut ta = (-self.half[k] - lo[k]) * inv;
            let mut tb = (self.half[k] - lo[k]) * inv;
            let mut s = -1.0;
            if ta > tb {
                std::mem::swap(&mut ta, &mut tb);
                s = 1.0;
            }
            if ta > t0 {
                t0 = ta;
                axis = k;
                sign = s;
            }
            t1 = t1.min(tb);
            if t0 > t1 {
                return None;
            }
        }
        (t0 > t_min && t0 <= t1).then_some((t0, axis, sign))
    }

    /// Radius of the footprint's bounding circle, m.
    pub fn radius_xz(&self) -> f32 {
        (self.half.x * self.half.x + self.half.z * self.half.z).sqrt()
    }
}

/// Geometry of an object.
#[derive(Clone, Copy, Debug)]
pub enum Shape {
    /// A yawed box.
    Box(BoxShape),
    /// A sphere (centre, radius).
    Sphere(V3, f32),
}

/// A static object.
#[derive(Clone, Copy, Debug)]
pub struct Object {
    /// Geometry.
    pub shape: Shape,
    /// Surface.
    pub material: Material,
    /// The label its pixels get.
    pub label: Label,
}

/// How a dynamic object moves.
#[derive(Clone, Copy, Debug)]
pub enum Mover {
    /// Straight line: position `p0 + v (t - t0)` for t in `[t0, t1]`, fixed yaw.
    Linear {
        /// Position at t0 (ground centre), m.
        p0: V3,
        /// Velocity, m/s.
        v: V3,
        /// Start and end of activity, s.
        t0: f64,
        /// See `t0`.
        t1: f64,
        /// Yaw, rad.
        yaw: f32,
    },
    /// Ahead of the camera along its path by `gap_m`, offset `lateral_m` to the left, during
    /// `[t0, t1]` (a leading vehicle or a person walking ahead).
    Lead {
        /// Path distance ahead of the camera, m.
        gap_m: f64,
        /// Lateral offset, m (positive: left of the path).
        lateral_m: f64,
        /// Activity window, s.
        t0: f64,
        /// See `t0`.
        t1: f64,
    },
}

/// A moving object.
#[derive(Clone, Copy, Debug)]
pub struct Dynamic {
    /// Half extents (x across, y up, z along its heading), m.
    pub half: V3,
    /// Motion.
    pub mover: Mover,
    /// Surface.
    pub material: Material,
}

/// A ray hit.
#[derive(Clone, Copy, Debug)]
pub struct Hit {
    /// Distance along the (unit) ray, m.
    pub t: f32,
    /// World position.
    pub p: V3,
    /// Unit normal facing the ray.
    pub n: V3,
    /// Texture coordinates, m.
    pub uv: [f32; 2],
    /// Surface.
    pub material: Material,
    /// What was hit.
    pub what: HitKind,
    /// Label of the object (ground: None).
    pub label: Label,
}

/// What a ray hit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HitKind {
    /// The ground plane y = 0.
    Ground,
    /// The ceiling plane (indoors).
    Ceiling,
    /// Static object `i`.
    Static(u32),
    /// Dynamic object `i`.
    Dynamic(u32),
}

/// A dynamic object placed at one time.
#[derive(Clone, Copy, Debug)]
pub struct PlacedDynamic {
    /// Index in the world's dynamic list.
    pub index: u32,
    /// Its box at that time.
    pub shape: BoxShape,
    /// Surface.
    pub material: Material,
}

/// The static scene.
#[derive(Clone, Debug)]
pub struct Scene {
    /// Static objects.
    pub objects: Vec<Object>,
    /// Dynamic objects.
    pub dynamics: Vec<Dynamic>,
    /// Indoors: ceiling height, m.
    pub ceiling_m: Option<f32>,
    /// Grid origin (x, z), m.
    origin: (f32, f32),
    /// Grid size in cells.
    dims: (i32, i32),
    cells: Vec<Vec<u32>>,
    /// Highest point of any static object, m (rays above it and rising hit nothing static).
    top_y: f32,
    /// Seed of the ground textures.
    pub seed: u32,
}

fn face_uv(local: &V3, axis: usize) -> [f32; 2] {
    match axis {
        0 => [local.z, local.y],
        1 => [local.x, local.z],
        _ => [local.x, local.y],
    }
}

impl Scene {
    /// Builds the grid over the objects.
    pub fn new(
        objects: Vec<Object>,
        dynamics: Vec<Dynamic>,
        ceiling_m: Option<f32>,
        seed: u32,
    ) -> Self {
        let mut lo = (f32::INFINITY, f32::INFINITY);
        let mut hi = (f32::NEG_INFINITY, f32::NEG_INFINITY);
        let bounds = |o: &Object| match o.shape {
            Shape::Box(b) => (b.center.x, b.center.z, b.radius_xz()),
            Shape::Sphere(c, r) => (c.x, c.z, r),
        };
        for o in &objects {
            let (x, z, r) = bounds(o);
            lo = (lo.0.min(x - r), lo.1.min(z - r));
            hi = (hi.0.max(x + r), hi.1.max(z + r));
        }
        if objects.is_empty() {
            lo = (0.0, 0.0);
            hi = (GRID_CELL_M, GRID_CELL_M);
        }
        let dims = (
            (((hi.0 - lo.0) / GRID_CELL_M).ceil() as i32).max(1),
            (((hi.1 - lo.1) / GRID_CELL_M).ceil() as i32).max(1),
        );
        let mut cells = vec![Vec::new(); (dims.0 * dims.1) as usize];
        for (i, o) in objects.iter().enumerate() {
            let (x, z, r) = bounds(o);
            let cx0 = (((x - r - lo.0) / GRID_CELL_M).floor() as i32).clamp(0, dims.0 - 1);
            let cx1 = (((x + r - lo.0) / GRID_CELL_M).floor() as i32).clamp(0, dims.0 - 1);
            let cz0 = (((z - r - lo.1) / GRID_CELL_M).floor() as i32).clamp(0, dims.1 - 1);
            let cz1 = (((z + r - lo.1) / GRID_CELL_M).floor() as i32).clamp(0, dims.1 - 1);
            for cz in cz0..=cz1 {
                for cx in cx0..=cx1 {
                    cells[(cz * dims.0 + cx) as usize].push(i as u32);
                }
            }
        }
        let top_y = objects
            .iter()
            .map(|o| match o.shape {
                Shape::Box(b) => b.center.y + b.half.y,
                Shape::Sphere(c, r) => c.y + r,
            })
            .fold(0.0f32, f32::max);
        Self {
            objects,
            dynamics,
            ceiling_m,
            top_y,
            origin: lo,
            dims,
            cells,
            seed,
        }
    }

    fn hit_object(&self, i: u32, o: &V3, d: &V3, best: f32) -> Option<Hit> {
        let obj = &self.objects[i as usize];
        match obj.shape {
            Shape::Box(b) => {
                let (t, axis, sign) = b.intersect(o, d, 1e-3)?;
                if t >= best {
                    return None;
                }
                let p = o + d * t;
                let local = b.local_of(&(p - b.center));
                let mut nl = V3::zeros();
                nl[axis] = sign;
                Some(Hit {
                    t,
                    p,
                    n: b.world_of(&nl),
                    uv: face_uv(&(local + b.half), axis),
                    material: obj.material,
                    what: HitKind::Static(i),
                    label: obj.label,
                })
            }
            Shape::Sphere(c, r) => {
                let oc = o - c;
                let bq = oc.dot(d);
                let cq = oc.dot(&oc) - r * r;
                let disc = bq * bq - cq;
                if disc < 0.0 {
                    return None;
                }
                let t = -bq - disc.sqrt();
                if t <= 1e-3 || t >= best {
                    return None;
                }
                let p = o + d * t;
                Some(Hit {
                    t,
                    p,
                    n: (p - c) / r,
                    uv: [p.x, p.y],
                    material: obj.material,
                    what: HitKind::Static(i),
                    label: obj.label,
                })
            }
        }
    }

    /// Nearest static hit (objects only, no planes) closer than `best`.
    fn trace_static(&self, o: &V3, d: &V3, mut best: f32) -> Option<Hit> {
        let mut hit: Option<Hit> = None;
        // Clip the ray to the grid's box in xz.
        let (gx0, gz0) = self.origin;
        let (gx1, gz1) = (
            gx0 + self.dims.0 as f32 * GRID_CELL_M,
            gz0 + self.dims.1 as f32 * GRID_CELL_M,
        );
        let mut t_in: f32 = 0.0;
        let mut t_out = best;
        if d.y > 1e-6 {
            if o.y > self.top_y {
                return None;
            }
            t_out = t_out.min((self.top_y - o.y) / d.y);
        }
        for (oc, dc, lo, hi) in [(o.x, d.x, gx0, gx1), (o.z, d.z, gz0, gz1)] {
            if dc.abs() < 1e-12 {
                if oc < lo || oc > hi {
                    return None;
                }
            } else {
                let (a, b) = ((lo - oc) / dc, (hi - oc) / dc);
                t_in = t_in.max(a.min(b));
                t_out = t_out.min(a.max(b));
            }
        }
        if t_in > t_out {
            return None;
        }
        let start = o + d * (t_in + 1e-4);
        let mut cx = (((start.x - gx0) / GRID_CELL_M).floor() as i32).clamp(0, self.dims.0 - 1);
        let mut cz = (((start.z - gz0) / GRID_CELL_M).floor() as i32).clamp(0, self.dims.1 - 1);
        let step_x = if d.x > 0.0 { 1 } else { -1 };
        let step_z = if d.z > 0.0 { 1 } else { -1 };
        let next_bound = |c: i32, step: i32, org: f32| {
            org + (c + if step > 0 { 1 } else { 0 }) as f32 * GRID_CELL_M
        };
        let mut t_max_x = if d.x.abs() < 1e-12 {
            f32::INFINITY
        } else {
            (next_bound(cx, step_x, gx0) - o.x) / d.x
        };
        let mut t_max_z = if d.z.abs() < 1e-12 {
            f32::INFINITY
        } else {
            (next_bound(cz, step_z, gz0) - o.z) / d.z
        };
        let dt_x = if d.x.abs() < 1e-12 {
            f32::INFINITY
        } else {
            GRID_CELL_M / d.x.abs()
        };
        let dt_z = if d.z.abs() < 1e-12 {
            f32::INFINITY
        } else {
            GRID_CELL_M / d.z.abs()
        };
        loop {
            for &i in &self.cells[(cz * self.dims.0 + cx) as usize] {
                if let Some(h) = self.hit_object(i, o, d, best) {
                    best = h.t;
                    hit = Some(h);
                }
            }
            let t_cell_exit = t_max_x.min(t_max_z);
            if best <= t_cell_exit || t_cell_exit > t_out {
                break;
            }
            if t_max_x < t_max_z {
                cx += step_x;
                t_max_x += dt_x;
                if cx < 0 || cx >= self.dims.0 {
                    break;
                }
            } else {
                cz += step_z;
                t_max_z += dt_z;
                if cz < 0 || cz >= self.dims.1 {
                    break;
                }
            }
        }
        hit
    }

    /// Nearest hit of the ray `o + t d` (unit `d`) among the ground, ceiling, static objects and
    /// the dynamic objects `dyns`; `skip_ground` for reflected rays off the floor.
    pub fn trace(&self, o: &V3, d: &V3, dyns: &[PlacedDynamic], skip_ground: bool) -> Option<Hit> {
        let mut best = MAX_RAY_M;
        let mut hit: Option<Hit> = None;
        if !skip_ground && d.y < -1e-6 && o.y > 0.0 {
            let t = -o.y / d.y;
            if t < best {
                let p = o + d * t;
                best = t;
                hit = Some(Hit {
                    t,
                    p,
                    n: V3::new(0.0, 1.0, 0.0),
                    uv: [p.x, p.z],
                    material: if self.ceiling_m.is_some() {
                        Material::FloorTiles
                    } else {
                        Material::Asphalt
                    },
                    what: HitKind::Ground,
                    label: Label::None,
                });
            }
        }
        if let Some(hc) = self.ceiling_m {
            if d.y > 1e-6 && o.y < hc {
                let t = (hc - o.y) / d.y;
                if t < best {
                    let p = o + d * t;
                    best = t;
                    hit = Some(Hit {
                        t,
                        p,
                        n: V3::new(0.0, -1.0, 0.0),
                        uv: [p.x, p.z],
                        material: Material::Ceiling,
                        what: HitKind::Ceiling,
                        label: Label::None,
                    });
                }
            }
        }
        if let Some(h) = self.trace_static(o, d, best) {
            best = h.t;
            hit = Some(h);
        }
        if let Some(h) = trace_dynamic(dyns, o, d, best) {
            hit = Some(h);
        }
        hit
    }
}

/// Nearest hit among placed dynamic objects closer than `best`.
pub fn trace_dynamic(dyns: &[PlacedDynamic], o: &V3, d: &V3, best: f32) -> Option<Hit> {
    let mut best = best;
    let mut hit = None;
    for pd in dyns {
        if let Some((t, axis, sign)) = pd.shape.intersect(o, d, 1e-3) {
            if t < best {
                best = t;
                let p = o + d * t;
                let local = pd.shape.local_of(&(p - pd.shape.center));
                let mut nl = V3::zeros();
                nl[axis] = sign;
                hit = Some(Hit {
                    t,
                    p,
                    n: pd.shape.world_of(&nl),
                    uv: face_uv(&(local + pd.shape.half), axis),
                    material: pd.material,
                    what: HitKind::Dynamic(pd.index),
                    label: Label::Dynamic,
                });
            }
        }
    }
    hit
}

fn tone(seed: u32, k: u32) -> f32 {
    unit(hash32(seed.wrapping_mul(31).wrapping_add(k)))
}

/// Albedo in [0, 1] of `material` at a hit, for a sample of world size `fp` (m).
pub fn albedo(material: Material, uv: [f32; 2], p: &V3, fp: f32, scene_seed: u32) -> f32 {
    let [u, v] = uv;
    let c = |x: f32| x.clamp(0.02, 0.98);
    match material {
        Material::Asphalt => {
            let s = scene_seed;
            let grain = fbm2(u, v, 0.16, 5, 0.7, fp, s ^ 0x11);
            let patches = fbm2(u, v, 6.0, 4, 0.5, fp, s ^ 0x22);
            let cracks = fbm2(u, v, 1.5, 3, 0.5, fp, s ^ 0x33).abs();
            let crack = 1.0 - 0.5 * (1.0 - noise::filtered_step(0.03, cracks, fp / 1.5));
            // Lane-like paint stripes along x every 3.5 m (dashed).
            let stripe = filtered_lines(u, 3.5, 0.15, fp) * filtered_lines(v, 6.0, 3.0, fp);
            c((0.38 + 0.14 * patches + 0.25 * grain) * crack + 0.45 * stripe)
        }
        Material::FloorTiles => {
            let s = scene_seed;
            let tu = (u / 0.6).floor() as i32;
            let tv = (v / 0.6).floor() as i32;
            let t_tone = unit(hash2(tu, tv, s ^ 0x44));
            let tone_w = noise::aa_weight(0.6, fp);
            let grout = filtered_lines(u, 0.6, 0.012, fp).max(filtered_lines(v, 0.6, 0.012, fp));
            let speck = fbm2(u, v, 0.1, 4, 0.7, fp, s ^ 0x55);
            let stains = fbm2(u, v, 2.0, 3, 0.5, fp, s ^ 0x66);
            c(0.5 + 0.25 * tone_w * (t_tone - 0.5) + 0.22 * speck + 0.12 * stains - 0.3 * grout)
        }
        Material::Ceiling => {
            let s = scene_seed;
            let lamp =
                filtered_lines(u + 0.6, 4.0, 1.2, fp) * filtered_lines(v + 0.3, 4.0, 0.6, fp);
            let grid = filtered_lines(u, 1.2, 0.03, fp).max(filtered_lines(v, 1.2, 0.03, fp));
            let n = fbm2(u, v, 0.6, 5, 0.7, fp, s ^ 0x77);
            c(0.6 + 0.2 * n - 0.25 * grid) * (1.0 - lamp) + lamp
        }
        Material::Brick(s) => {
            let (bw, bh) = (0.25, 0.085);
            let row = (v / bh).floor();
            let shift = if (row as i32) % 2 == 0 { 0.0 } else { 0.5 * bw };
            let col = ((u + shift) / bw).floor();
            let b_tone = unit(hash2(col as i32, row as i32, s));
            let tone_w = noise::aa_weight(bh, fp);
            let mortar =
                filtered_lines(v, bh, 0.012, fp).max(filtered_lines(u + shift, bw, 0.012, fp));
            let grain = fbm2(u, v, 0.06, 3, 0.6, fp, s ^ 0x88);
            let dirt = fbm2(u, v, 3.0, 3, 0.5, fp, s ^ 0x99);
            let base = 0.25 + 0.35 * tone(s, 1);
            c(base + 0.22 * tone_w * (b_tone - 0.5) + 0.07 * grain + 0.1 * dirt + 0.25 * mortar)
        }
        Material::Plaster(s) => {
            let n = fbm2(u, v, 2.0, 9, 0.7, fp, s);
            let stains = fbm2(u, v, 0.5, 3, 0.5, fp, s ^ 0xab).max(0.0);
            c(0.42 + 0.3 * tone(s, 2) + 0.34 * n - 0.3 * stains)
        }
        Material::Poster(s) => poster(u, v, fp, s),
        Material::Foliage(s) => {
            let n = fbm3([p.x, p.y, p.z], 1.0, 7, 0.65, fp, s);
            c(0.3 + 0.35 * n + 0.1 * tone(s, 3))
        }
        Material::Bark(s) => {
            let n = fbm2(u * 6.0, v, 0.5, 5, 0.6, fp, s);
            c(0.25 + 0.2 * n)
        }
        Material::Vehicle(s) => {
            let base = 0.15 + 0.7 * tone(s, 4);
            // Windows band in the upper part, wheels dark at the bottom.
            let win = noise::filtered_step(1.05, v, fp) * (1.0 - noise::filtered_step(1.45, v, fp));
            let panel = filtered_lines(u, 1.1, 0.02, fp);
            let n = fbm2(u, v, 0.4, 4, 0.5, fp, s);
            let plate = fbm2(u, v, 0.08, 3, 0.6, fp, s ^ 0x5);
            c(base * (1.0 - 0.7 * win) + 0.1 * n + 0.05 * plate - 0.2 * panel)
        }
        Material::Clothing(s) => {
            let stripes = filtered_lines(v, 0.08 + 0.1 * tone(s, 5), 0.04, fp);
            let n = fbm2(u, v, 0.2, 4, 0.6, fp, s);
            let top = noise::filtered_step(0.85, v, fp);
            c(0.2
                + 0.5 * tone(s, 6) * top
                + 0.5 * tone(s, 7) * (1.0 - top)
                + 0.25 * stripes * top
                + 0.1 * n)
        }
        Material::Wood(s) => {
            let planks = filtered_lines(v, 0.15, 0.01, fp);
            let grainv = fbm2(u * 0.2, v * 4.0, 0.5, 5, 0.6, fp, s);
            c(0.45 + 0.2 * tone(s, 8) + 0.15 * grainv - 0.3 * planks)
        }
        Material::LowTexture(s) => {
            // Barely any signal: a 1 % variation over metres.
            c(0.55 + 0.3 * tone(s, 9) + 0.01 * fbm2(u, v, 3.0, 2, 0.5, fp, s))
        }
        Material::Repetitive(s) => {
            // Identical windows on a grid, no per-cell variation.
            let a = filtered_lines(u, 1.0, 0.35, fp);
            let b = filtered_lines(v, 1.2, 0.5, fp);
            c(0.7 - 0.5 * a * b + 0.05 * tone(s, 10))
        }
    }
}

/// A poster: a few overlapping rectangles and discs of random tones over a noise ground.
fn poster(u: f32, v: f32, fp: f32, s: u32) -> f32 {
    let mut val = 0.3 + 0.4 * tone(s, 20) + 0.15 * fbm2(u, v, 0.4, 5, 0.6, fp, s);
    for k in 0..10u32 {
        let cx = 0.2 + 2.6 * tone(s, 30 + k);
        let cy = 0.2 + 2.6 * tone(s, 50 + k);
        let r = 0.08 + 0.35 * tone(s, 70 + k);
        let t = tone(s, 90 + k);
        let inside = if k % 2 == 0 {
            let d = ((u - cx) * (u - cx) + (v - cy) * (v - cy)).sqrt();
            1.0 - noise::filtered_step(r, d, fp)
        } else {
            let dx = (u - cx).abs() - r;
            let dy = (v - cy).abs() - 0.6 * r;
            1.0 - noise::filtered_step(0.0, dx.max(dy), fp)
        };
        val = val * (1.0 - inside) + t * inside;
    }
    // Text-like fine lines.
    let text = filtered_lines(v, 0.05, 0.015, fp)
        * (fbm2(u, v, 0.1, 2, 0.5, fp, s ^ 0x3).max(0.0) * 4.0).min(1.0);
    (val * (1.0 - 0.6 * text)).clamp(0.02, 0.98)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_hits_the_near_face() {
        let b = BoxShape::new(V3::new(0.0, 1.0, 10.0), V3::new(1.0, 1.0, 1.0), 0.3);
        let o = V3::new(0.0, 1.0, 0.0);
        let d = V3::new(0.0, 0.0, 1.0);
        let (t, _, _) = b.intersect(&o, &d, 0.0).unwrap();
        // Near face of a yawed unit box: between 9 and 9 - (sqrt 2 - 1).
        assert!(t < 9.0 && t > 8.5, "{t}");
        assert!(b.intersect(&o, &(-d), 0.0).is_none());
    }

    #[test]
    fn grid_trace_equals_brute_force() {
        let mut objs = Vec::new();
        for i in 0..200u32 {
            let x = unit(hash32(i)) * 200.0 - 100.0;
            let z = unit(hash32(i + 1000)) * 200.0 - 100.0;
            let shape = if i % 3 == 0 {
                Shape::Sphere(V3::new(x, 2.0, z), 1.5)
            } else {
                Shape::Box(BoxShape::new(
                    V3::new(x, 2.0, z),
                    V3::new(2.0, 2.0, 3.0),
                    i as f32,
                ))
            };
            objs.push(Object {
                shape,
                material: Material::Plaster(i),
                label: Label::None,
            });
        }
        let scene = Scene::new(objs, vec![], None, 1);
        for k in 0..2000u32 {
            let a = unit(hash32(k * 7)) * core::f32::consts::TAU;
            let el = unit(hash32(k * 7 + 1)) * 0.3 - 0.1;
            let d = V3::new(a.cos() * el.cos(), el.sin(), a.sin() * el.cos()).normalize();
            let o = V3::new(
                unit(hash32(k * 7 + 2)) * 100.0 - 50.0,
                1.5,
                unit(hash32(k * 7 + 3)) * 100.0 - 50.0,
            );
            let fast = scene.trace_static(&o, &d, MAX_RAY_M).map(|h| h.t);
            let mut brute: Option<f32> = None;
            for i in 0..scene.objects.len() as u32 {
                if let Some(h) = scene.hit_object(i, &o, &d, brute.unwrap_or(MAX_RAY_M)) {
                    brute = Some(h.t);
                }
            }
            assert_eq!(fast, brute, "ray {k}");
        }
    }
}
