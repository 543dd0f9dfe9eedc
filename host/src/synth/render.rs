//! Rendering one stereo frame: ray casting with 2×2 supersampling and band-limited textures,
//! then the challenge effects (own shadow, wet-floor reflections, glare spots, lens flare,
//! motion blur, exposure, sensor noise) and the per-pixel depth and challenge labels.
//!
//! Depth and label come from the ray through the pixel centre. A label names what produced the
//! pixel: dynamic objects, the own shadow, reflections and glare spots on the floor, flare in
//! image space, low-texture and repetitive surfaces. The depth of a labelled pixel is the depth
//! of the surface its centre ray hits (for reflections and glare: the floor; for flare: the
//! scene behind it), 0 for the sky.

use super::noise::{fbm2, filtered_step};
use super::world::{
    albedo, trace_dynamic, Hit, HitKind, Label, Material, Mover, PlacedDynamic, V3,
};
use super::{Challenges, Sequence};
use ivslam_core::camera::StereoCamera;
use ivslam_core::geometry::Se3;
use ivslam_core::rng::Rng;
use rayon::prelude::*;

/// Sub-pixel sample offsets (2×2 ordered grid).
pub const SUBSAMPLES: [(f32, f32); 4] =
    [(-0.25, -0.25), (0.25, -0.25), (-0.25, 0.25), (0.25, 0.25)];
/// Exposure time at full motion-blur intensity, s.
pub const MAX_EXPOSURE_S: f64 = 0.03;
/// Sensor noise at full intensity, grey levels (σ).
pub const MAX_NOISE_DN: f32 = 8.0;
/// A pixel is labelled with an additive effect (flare, glare) when it adds at least this much
/// intensity (on a 0..1 scale), or with a blend (reflection, shadow) above this weight.
pub const LABEL_THRESHOLD: f32 = 0.12;
/// Depth written for the sky (none), m.
pub const SKY_DEPTH: f32 = 0.0;
/// Depth assumed for sky pixels when computing motion blur, m.
const BLUR_SKY_DEPTH_M: f32 = 500.0;

/// One rendered view.
#[derive(Clone, Debug)]
pub struct View {
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Grey image.
    pub image: Vec<u8>,
    /// z-depth of the centre ray's hit, m (0: sky).
    pub depth: Vec<f32>,
    /// Challenge label per pixel.
    pub label: Vec<u8>,
}

/// Global (per frame) challenge figures.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct FrameEffects {
    /// Exposure gain applied.
    pub gain: f32,
    /// Noise σ, grey levels.
    pub noise_dn: f32,
    /// 95th percentile motion-blur length in the left image, px.
    pub blur_px_p95: f32,
    /// Whether the sun (flare source) was visible and unoccluded.
    pub flare: bool,
}

/// A rendered stereo frame.
#[derive(Clone, Debug)]
pub struct RenderedFrame {
    /// Frame index.
    pub index: usize,
    /// Time, s.
    pub t_s: f64,
    /// world_from_cam of the left camera.
    pub world_from_left: Se3<f64>,
    /// Left view.
    pub left: View,
    /// Right view.
    pub right: View,
    /// Global effects.
    pub effects: FrameEffects,
}

/// Dynamic objects active at time `t`.
pub fn place_dynamics(seq: &Sequence, t: f64) -> Vec<PlacedDynamic> {
    let mut out = Vec::new();
    for (i, d) in seq.scene.dynamics.iter().enumerate() {
        let (center, yaw) = match d.mover {
            Mover::Linear { p0, v, t0, t1, yaw } => {
                if t < t0 || t > t1 {
                    continue;
                }
                (p0 + v * (t - t0) as f32, yaw)
            }
            Mover::Lead {
                gap_m,
                lateral_m,
                t0,
                t1,
            } => {
                if t < t0 || t > t1 {
                    continue;
                }
                // Merges in from 4 m to the side over 1.5 s and out again at the end.
                let ramp = ((t - t0).min(t1 - t) / 1.5).clamp(0.0, 1.0);
                let ramp = ramp * ramp * (3.0 - 2.0 * ramp);
                let lat = lateral_m + 4.0 * (1.0 - ramp);
                let arc = seq.motion.arc_at(t) + gap_m + d.half.z as f64;
                let (x, z, yaw) = seq.motion.ground_at_arc(arc);
                let (lx, lz) = (yaw.cos(), -yaw.sin());
                (
                    V3::new((x + lat * lx) as f32, d.half.y, (z + lat * lz) as f32),
                    yaw as f32,
                )
            }
        };
        out.push(PlacedDynamic {
            index: i as u32,
            shape: super::world::BoxShape::new(center, d.half, yaw),
            material: d.material,
        });
    }
    out
}

/// Camera for the renderer in f32: rotation columns and centre.
#[derive(Clone, Copy, Debug)]
pub struct RayCamera {
    /// world_from_cam rotation, row-major.
    pub r: [[f32; 3]; 3],
    /// Camera centre in the world, m.
    pub o: V3,
    /// fx, fy, cx, cy.
    pub k: [f32; 4],
}

impl RayCamera {
    /// From a pose and intrinsics.
    pub fn new(world_from_cam: &Se3<f64>, cam: &StereoCamera<f64>) -> Self {
        let m = world_from_cam.rot.matrix();
        let mut r = [[0f32; 3]; 3];
        for (i, row) in r.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = m[(i, j)] as f32;
            }
        }
        let t = world_from_cam.trans;
        Self {
            r,
            o: V3::new(t.x as f32, t.y as f32, t.z as f32),
            k: [
                cam.fx() as f32,
                cam.fy() as f32,
                cam.cx() as f32,
                cam.cy() as f32,
            ],
        }
    }

    /// Unit world direction through pixel (u, v) and the camera-frame z of that unit ray.
    pub fn ray(&self, u: f32, v: f32) -> (V3, f32) {
        let dc = V3::new(
            (u - self.k[2]) / self.k[0],
            (v - self.k[3]) / self.k[1],
            1.0,
        );
        let n = dc.norm();
        let dc = dc / n;
        let r = &self.r;
        let dw = V3::new(
            r[0][0] * dc.x + r[0][1] * dc.y + r[0][2] * dc.z,
            r[1][0] * dc.x + r[1][1] * dc.y + r[1][2] * dc.z,
            r[2][0] * dc.x + r[2][1] * dc.y + r[2][2] * dc.z,
        );
        (dw, dc.z)
    }

    /// Camera-frame point of a world point.
    pub fn to_cam(&self, p: &V3) -> V3 {
        let d = p - self.o;
        let r = &self.r;
        V3::new(
            r[0][0] * d.x + r[1][0] * d.y + r[2][0] * d.z,
            r[0][1] * d.x + r[1][1] * d.y + r[2][1] * d.z,
            r[0][2] * d.x + r[1][2] * d.y + r[2][2] * d.z,
        )
    }
}

struct Ctx<'a> {
    seq: &'a Sequence,
    dyns: &'a [PlacedDynamic],
    cam: RayCamera,
    /// Ground point and heading of the vehicle (for the own shadow).
    shadow_frame: (f32, f32, f32, f32),
    /// Angular size of one pixel, rad.
    sample_angle: f32,
    ch: &'a Challenges,
}

/// Result of shading one ray.
struct Shade {
    value: f32,
    label: Label,
}

fn sky(seq: &Sequence, d: &V3) -> f32 {
    let el = d.y.clamp(-1.0, 1.0);
    let base = 0.75 + 0.2 * el;
    let clouds = fbm2(
        d.x / (d.y + 0.15),
        d.z / (d.y + 0.15),
        2.0,
        4,
        0.5,
        0.05,
        seq.seed as u32,
    );
    let sun = seq.sun.dot(d).max(0.0);
    (base + 0.05 * clouds + 0.25 * sun.powi(64)).min(1.0)
}

impl Ctx<'_> {
    fn light(&self, h: &Hit) -> f32 {
        if self.seq.scene.ceiling_m.is_some() {
            // Indoors: diffuse light from the ceiling plus ambient.
            0.55 + 0.45 * h.n.y.abs().max(0.3 * (h.n.x.abs() + h.n.z.abs()))
        } else {
            0.5 + 0.5 * self.seq.sun.dot(&h.n).max(0.0)
        }
    }

    fn surface_value(&self, h: &Hit, footprint: f32) -> f32 {
        if h.material == Material::Ceiling {
            return albedo(h.material, h.uv, &h.p, footprint, self.seq.scene.seed);
        }
        albedo(h.material, h.uv, &h.p, footprint, self.seq.scene.seed) * self.light(h)
    }

    /// Wetness / polish of the floor at p in [0, 1] (reflection weight before intensity).
    fn wetness(&self, p: &V3) -> f32 {
        let s = self.seq.scene.seed;
        let n = fbm2(p.x, p.z, 5.0, 3, 0.5, 0.05, s ^ 0xbeef);
        // Puddles where the low-frequency noise is high; indoors the floor is polished in
        // larger areas.
        let th = if self.seq.scene.ceiling_m.is_some() {
            0.05
        } else {
            0.2
        };
        filtered_step(th, n, 0.08)
    }

    /// Own shadow weight at ground point p.
    fn shadow(&self, p: &V3) -> f32 {
        let (gx, gz, fx, fz) = self.shadow_frame;
        let (dx, dz) = (p.x - gx, p.z - gz);
        let along = dx * fx + dz * fz;
        let across = dx * fz - dz * fx;
        let big = self.seq.motion.vehicle == super::motion::Vehicle::Car;
        let (c, a, b) = if big {
            (3.2, 2.2, 1.2)
        } else {
            (0.9, 0.6, 0.35)
        };
        let r = ((along - c) / a).powi(2) + (across / b).powi(2);
        1.0 - filtered_step(0.7, r.sqrt(), 0.5)
    }

    /// Shades a ray; with `colour = false` only the hit and the label are computed (the centre
    /// ray of a pixel), not the texture nor the reflected ray.
    fn shade(&self, o: &V3, d: &V3, colour: bool, sample_angle: f32) -> (Shade, Option<Hit>) {
        let Some(h) = self.seq.scene.trace(o, d, self.dyns, false) else {
            return (
                Shade {
                    value: sky(self.seq, d),
                    label: Label::None,
                },
                None,
            );
        };
        // Footprint: distance × sample angle, stretched by the grazing angle.
        let cos_i = h.n.dot(d).abs().max(0.15);
        let footprint = h.t * sample_angle / cos_i;
        let mut value = if colour {
            self.surface_value(&h, footprint)
        } else {
            0.0
        };
        let mut label = h.label;
        if h.what == HitKind::Ground {
            let ch = self.ch;
            // Own shadow.
            if ch.shadow > 0.0 {
                let s = self.shadow(&h.p) * ch.shadow;
                value *= 1.0 - 0.65 * s;
                if s > LABEL_THRESHOLD * 2.0 {
                    label = Label::Shadow;
                }
            }
            // Wet floor: mirror the scene; glare spot of the light source.
            if ch.reflection > 0.0 || ch.glare > 0.0 {
                let w = self.wetness(&h.p);
                if w > 0.0 {
                    let rd = V3::new(d.x, -d.y, d.z);
                    let refl_w = 0.75 * w * ch.reflection;
                    if refl_w > 0.0 && colour {
                        let rv = match self.seq.scene.trace(&h.p, &rd, self.dyns, true) {
                            Some(rh) => {
                                let fp2 =
                                    (h.t + rh.t) * sample_angle / rh.n.dot(&rd).abs().max(0.15);
                                self.surface_value(&rh, fp2)
                            }
                            None => sky(self.seq, &rd),
                        };
                        value = value * (1.0 - refl_w) + rv * refl_w;
                    }
                    if refl_w > 2.0 * LABEL_THRESHOLD {
                        label = Label::Reflection;
                    }
                    if ch.glare > 0.0 {
                        let mut g = 0.0;
                        for l in self.seq.lights(&h.p) {
                            g += rd.dot(&l).max(0.0).powi(300);
                        }
                        let add = 1.5 * g * w * ch.glare;
                        value += add;
                        if add > LABEL_THRESHOLD {
                            label = Label::Glare;
                        }
                    }
                }
            }
        }
        (Shade { value, label }, Some(h))
    }
}

/// A small id of what a ray hit (0 sky), to find geometric edges between pixels.
fn hit_id(hit: &Option<Hit>) -> u32 {
    match hit.map(|h| h.what) {
        None => 0,
        Some(HitKind::Ground) => 1,
        Some(HitKind::Ceiling) => 2,
        Some(HitKind::Static(i)) => 3 + i,
        Some(HitKind::Dynamic(i)) => 0x8000_0000 | i,
    }
}

/// Relative depth step between neighbours that counts as a geometric edge.
pub const EDGE_DEPTH_STEP: f32 = 0.05;

/// Renders one view (no image-space effects yet): linear intensity, depth, labels.
///
/// Adaptive supersampling: every pixel gets one centre ray, shaded with a one-pixel texture
/// footprint (textures are band-limited, so this is alias-free inside a surface); pixels on a
/// geometric edge (a 4-neighbour hits another object or lies [`EDGE_DEPTH_STEP`] deeper or
/// nearer) and pixels that mirror the scene (reflections, glare) are re-rendered with the
/// [`SUBSAMPLES`] at half-pixel footprints and averaged.
fn render_view(ctx: &Ctx, w: u32, h: u32) -> (Vec<f32>, Vec<f32>, Vec<u8>) {
    let (wu, hu) = (w as usize, h as usize);
    let n = wu * hu;
    let mut color = vec![0f32; n];
    let mut depth = vec![0f32; n];
    let mut label = vec![0u8; n];
    let mut ids = vec![0u32; n];
    let pixel_angle = ctx.sample_angle;
    color
        .par_chunks_mut(wu)
        .zip(depth.par_chunks_mut(wu))
        .zip(label.par_chunks_mut(wu))
        .zip(ids.par_chunks_mut(wu))
        .enumerate()
        .for_each(|(v, (((crow, drow), lrow), irow))| {
            for u in 0..wu {
                let (d, zc) = ctx.cam.ray(u as f32, v as f32);
                let (sh, hit) = ctx.shade(&ctx.cam.o, &d, true, pixel_angle);
                drow[u] = hit.map_or(SKY_DEPTH, |hh| hh.t * zc);
                lrow[u] = sh.label as u8;
                irow[u] = hit_id(&hit);
                crow[u] = sh.value;
            }
        });
    let edge = |k: usize, k2: usize| {
        ids[k] != ids[k2] || {
            let (a, b) = (depth[k], depth[k2]);
            (a - b).abs() > EDGE_DEPTH_STEP * a.min(b)
        }
    };
    let needs: Vec<bool> = (0..n)
        .into_par_iter()
        .map(|k| {
            let (u, v) = (k % wu, k / wu);
            let l = label[k];
            l == Label::Reflection as u8
                || l == Label::Glare as u8
                || (u > 0 && edge(k, k - 1))
                || (u + 1 < wu && edge(k, k + 1))
                || (v > 0 && edge(k, k - wu))
                || (v + 1 < hu && edge(k, k + wu))
        })
        .collect();
    color.par_chunks_mut(wu).enumerate().for_each(|(v, crow)| {
        for u in 0..wu {
            if !needs[v * wu + u] {
                continue;
            }
            let mut acc = 0.0;
            for &(du, dv) in &SUBSAMPLES {
                let (ds, _) = ctx.cam.ray(u as f32 + du, v as f32 + dv);
                acc += ctx.shade(&ctx.cam.o, &ds, true, 0.5 * pixel_angle).0.value;
            }
            crow[u] = acc / SUBSAMPLES.len() as f32;
        }
    });
    (color, depth, label)
}

/// Direction from the camera to the unoccluded light that flares the lens: the sun outdoors; indoors
/// the ceiling lamp (panel centres every 4 m, see `Material::Ceiling`) within
/// [`FLARE_LAMP_RANGE_M`] closest to the optical axis.
fn flare_source(seq: &Sequence, cam: &RayCamera) -> Option<V3> {
    let Some(hc) = seq.scene.ceiling_m else {
        // The sun: occluded when any static object lies towards it.
        return seq
            .scene
            .trace(&cam.o, &seq.sun, &[], true)
            .is_none()
            .then_some(seq.sun);
    };
    let fwd = V3::new(cam.r[0][2], cam.r[1][2], cam.r[2][2]);
    let (bx, bz) = ((cam.o.x / 4.0).floor() * 4.0, (cam.o.z / 4.0).floor() * 4.0);
    let n = (FLARE_LAMP_RANGE_M / 4.0).ceil() as i32;
    let mut best: Option<(f32, V3)> = None;
    for i in -n..=n {
        for j in -n..=n {
            let l = V3::new(bx + 4.0 * i as f32, hc, bz + 4.0 * j as f32) - cam.o;
            let dist = l.norm();
            if dist > FLARE_LAMP_RANGE_M {
                continue;
            }
            let d = l / dist;
            let c = d.dot(&fwd);
            if best.is_some_and(|(bc, _)| bc >= c) {
                continue;
            }
            // Unoccluded: the first hit towards the lamp is the ceiling at the lamp.
            let visible = seq
                .scene
                .trace(&cam.o, &d, &[], true)
                .is_none_or(|h| h.what == HitKind::Ceiling && h.t > dist - 0.05);
            if visible {
                best = Some((c, d));
            }
        }
    }
    best.map(|(_, d)| d)
}

/// Indoor lamps farther than this do not flare the lens, m.
pub const FLARE_LAMP_RANGE_M: f32 = 10.0;

/// Adds lens flare and sun glare (image space) to `color`; labels the pixels it dominates.
fn lens_flare(
    seq: &Sequence,
    cam: &RayCamera,
    strength: f32,
    w: u32,
    h: u32,
    color: &mut [f32],
    label: &mut [u8],
) -> bool {
    let Some(dir) = flare_source(seq, cam) else {
        return false;
    };
    let sc = cam.to_cam(&(cam.o + dir));
    if sc.z < 0.2 {
        return false;
    }
    let us = cam.k[0] * sc.x / sc.z + cam.k[2];
    let vs = cam.k[1] * sc.y / sc.z + cam.k[3];
    let (wf, hf) = (w as f32, h as f32);
    let scale = wf.max(hf);
    // Fades when the sun is far outside the image.
    let out_u = (-us).max(us - wf).max(0.0);
    let out_v = (-vs).max(vs - hf).max(0.0);
    let off = (out_u * out_u + out_v * out_v).sqrt() / scale;
    let vis = (1.0 - off / 0.6).clamp(0.0, 1.0) * strength;
    if vis <= 0.0 {
        return false;
    }
    let (ccx, ccy) = (wf / 2.0, hf / 2.0);
    let ghosts = [
        (0.5f32, 0.03f32, 0.35f32),
        (0.9, 0.06, 0.25),
        (1.35, 0.02, 0.4),
        (1.8, 0.09, 0.18),
    ];
    color
        .par_chunks_mut(w as usize)
        .zip(label.par_chunks_mut(w as usize))
        .enumerate()
        .for_each(|(v, (crow, lrow))| {
            for u in 0..w as usize {
                let (x, y) = (u as f32 - us, v as f32 - vs);
                let r = (x * x + y * y).sqrt() / scale;
                let mut add =
                    0.9 * (-r * r / (2.0 * 0.05 * 0.05)).exp() + 0.25 / (1.0 + (r / 0.08).powi(2));
                // Six streaks.
                let ang = y.atan2(x);
                for k in 0..3 {
                    let a = ang - k as f32 * core::f32::consts::PI / 3.0 + 0.2;
                    let perp = (r * a.sin()).abs() * scale;
                    add += 0.5 * (-perp * perp / 4.0).exp() * (-r / 0.25).exp();
                }
                // Ghosts along the line from the sun through the image centre.
                for &(t, rad, inten) in &ghosts {
                    let gx = us + (ccx - us) * t;
                    let gy = vs + (ccy - vs) * t;
                    let dg = ((u as f32 - gx).powi(2) + (v as f32 - gy).powi(2)).sqrt() / scale;
                    add += inten * (1.0 - filtered_step(rad, dg, 0.01));
                }
                let add = add * vis;
                crow[u] += add;
                if add > LABEL_THRESHOLD {
                    lrow[u] = Label::Flare as u8;
                }
            }
        });
    true
}

/// Blurs `color` along each pixel's image motion over the exposure (depth-based flow).
fn motion_blur(
    color: &[f32],
    depth: &[f32],
    cam_now: &RayCamera,
    cam_then: &RayCamera,
    w: u32,
    h: u32,
) -> (Vec<f32>, f32) {
    let (wu, hu) = (w as usize, h as usize);
    let mut out = vec![0f32; wu * hu];
    let mut lens = vec![0f32; wu * hu];
    out.par_chunks_mut(wu)
        .zip(lens.par_chunks_mut(wu))
        .enumerate()
        .for_each(|(v, (orow, lrow))| {
            for u in 0..wu {
                let z = match depth[v * wu + u] {
                    d if d > 0.0 => d,
                    _ => BLUR_SKY_DEPTH_M,
                };
                let k = &cam_now.k;
                let pc = V3::new(
                    (u as f32 - k[2]) / k[0] * z,
                    (v as f32 - k[3]) / k[1] * z,
                    z,
                );
                let r = &cam_now.r;
                let pw = cam_now.o
                    + V3::new(
                        r[0][0] * pc.x + r[0][1] * pc.y + r[0][2] * pc.z,
                        r[1][0] * pc.x + r[1][1] * pc.y + r[1][2] * pc.z,
                        r[2][0] * pc.x + r[2][1] * pc.y + r[2][2] * pc.z,
                    );
                let q = cam_then.to_cam(&pw);
                let (du, dv) = if q.z > 0.05 {
                    (
                        k[0] * q.x / q.z + k[2] - u as f32,
                        k[1] * q.y / q.z + k[3] - v as f32,
                    )
                } else {
                    (0.0, 0.0)
                };
                let len = (du * du + dv * dv).sqrt().min(40.0);
                lrow[u] = len;
                let n = (len.ceil() as usize + 1).clamp(1, 16);
                let mut acc = 0.0;
                for s in 0..n {
                    let a = if n == 1 {
                        0.0
                    } else {
                        s as f32 / (n - 1) as f32
                    };
                    let x = (u as f32 + du * a).clamp(0.0, (wu - 1) as f32);
                    let y = (v as f32 + dv * a).clamp(0.0, (hu - 1) as f32);
                    acc += bilinear_f32(color, wu, hu, x, y);
                }
                orow[u] = acc / n as f32;
            }
        });
    let mut sorted = lens;
    sorted.sort_by(|a, b| a.total_cmp(b));
    let p95 = sorted[(sorted.len() * 95 / 100).min(sorted.len() - 1)];
    (out, p95)
}

fn bilinear_f32(img: &[f32], w: usize, h: usize, x: f32, y: f32) -> f32 {
    let x0 = (x as usize).min(w.saturating_sub(2));
    let y0 = (y as usize).min(h.saturating_sub(2));
    let (ax, ay) = (x - x0 as f32, y - y0 as f32);
    let p = |xx: usize, yy: usize| img[yy * w + xx];
    let top = p(x0, y0) * (1.0 - ax) + p(x0 + 1, y0) * ax;
    let bot = p(x0, y0 + 1) * (1.0 - ax) + p(x0 + 1, y0 + 1) * ax;
    top * (1.0 - ay) + bot * ay
}

/// Renders frame `i` of `seq`.
pub fn render_frame(seq: &Sequence, i: usize) -> RenderedFrame {
    let t = seq.frame_time(i);
    let pose_l = seq.motion.world_from_cam(t);
    let pose_r = pose_l * seq.left_from_right();
    let dyns = place_dynamics(seq, t);
    let (gx, gz, yaw) = seq.motion.ground_at(t);
    let ch = &seq.challenges;
    let gain = seq.exposure_gain(t);
    let noise_dn = MAX_NOISE_DN * ch.noise;
    let mut effects = FrameEffects {
        gain,
        noise_dn,
        ..Default::default()
    };
    let render_one = |k: usize, pose: &Se3<f64>, effects: &mut FrameEffects| {
        let cam = RayCamera::new(pose, &seq.camera);
        let ctx = Ctx {
            seq,
            dyns: &dyns,
            cam,
            shadow_frame: (gx as f32, gz as f32, yaw.sin() as f32, yaw.cos() as f32),
            sample_angle: 1.0 / cam.k[0],
            ch,
        };
        let (w, h) = (seq.width, seq.height);
        let (mut color, depth, mut label) = render_view(&ctx, w, h);
        if ch.flare > 0.0 {
            let f = lens_flare(seq, &cam, ch.flare, w, h, &mut color, &mut label);
            if k == 0 {
                effects.flare = f;
            }
        }
        if ch.motion_blur > 0.0 {
            let tau = MAX_EXPOSURE_S * ch.motion_blur as f64;
            let mut pose_then = seq.motion.world_from_cam(t - tau);
            if k == 1 {
                pose_then = pose_then * seq.left_from_right();
            }
            let cam_then = RayCamera::new(&pose_then, &seq.camera);
            let (blurred, p95) = motion_blur(&color, &depth, &cam, &cam_then, w, h);
            color = blurred;
            if k == 0 {
                effects.blur_px_p95 = p95;
            }
        }
        let mut rng = Rng::new(seq.seed ^ ((i as u64) << 20) ^ ((k as u64 + 1) << 56));
        let image: Vec<u8> = color
            .iter()
            .map(|&c| {
                let n = if noise_dn > 0.0 {
                    rng.normal() as f32 * noise_dn
                } else {
                    0.0
                };
                (c * gain * 255.0 + n).round().clamp(0.0, 255.0) as u8
            })
            .collect();
        View {
            width: w,
            height: h,
            image,
            depth,
            label,
        }
    };
    let left = render_one(0, &pose_l, &mut effects);
    let right = render_one(1, &pose_r, &mut effects);
    RenderedFrame {
        index: i,
        t_s: t,
        world_from_left: pose_l,
        left,
        right,
        effects,
    }
}

/// The centre-ray hit of pixel (u, v) of the left camera at frame `i` (for tests and tools).
pub fn probe_left(
    seq: &Sequence,
    i: usize,
    u: u32,
    v: u32,
) -> (Option<Hit>, f32, RayCamera, Vec<PlacedDynamic>) {
    let t = seq.frame_time(i);
    let pose = seq.motion.world_from_cam(t);
    let cam = RayCamera::new(&pose, &seq.camera);
    let dyns = place_dynamics(seq, t);
    let (d, zc) = cam.ray(u as f32, v as f32);
    (seq.scene.trace(&cam.o, &d, &dyns, false), zc, cam, dyns)
}

/// Distance along the centre ray of (u, v) to the nearest dynamic object, if any.
pub fn dynamic_distance(
    cam: &RayCamera,
    dyns: &[PlacedDynamic],
    u: u32,
    v: u32,
) -> Option<(f32, f32)> {
    let (d, zc) = cam.ray(u as f32, v as f32);
    trace_dynamic(dyns, &cam.o, &d, f32::INFINITY).map(|h| (h.t, zc))
}
