//! Placing a scene around a camera path: a street (facades, posters, trees, parked cars,
//! bins) or a room (walls with posters, furniture), plus the dynamic objects of the
//! `dynamic` challenge. Objects keep a clearance from the path so the camera never drives
//! through them.

use super::motion::{Motion, Vehicle};
use super::world::{BoxShape, Dynamic, Label, Material, Mover, Object, Scene, Shape, V3};
use super::Challenges;
use ivslam_core::rng::Rng;

/// Free corridor around a car's path (half width), m.
pub const CAR_CLEARANCE_M: f64 = 2.6;
/// Free corridor around a robot's path (half width), m.
pub const ROBOT_CLEARANCE_M: f64 = 0.9;
/// Room margin around the robot's path, m.
pub const ROOM_MARGIN_M: f64 = 2.5;
/// Room height, m.
pub const ROOM_HEIGHT_M: f32 = 3.0;

struct Placer<'a> {
    path: &'a [(f64, f64, f64)],
    clearance: f64,
}

impl Placer<'_> {
    /// Whether a footprint circle (x, z, r) keeps the clearance from every path point.
    fn free(&self, x: f64, z: f64, r: f64) -> bool {
        let lim = self.clearance + r;
        self.path
            .iter()
            .all(|&(px, pz, _)| (px - x) * (px - x) + (pz - z) * (pz - z) >= lim * lim)
    }

    /// Whether a yawed box footprint keeps the clearance (tested on its boundary samples).
    fn free_box(&self, b: &BoxShape) -> bool {
        let (c, s) = (b.cos_sin.0 as f64, b.cos_sin.1 as f64);
        let (hx, hz) = (b.half.x as f64, b.half.z as f64);
        let step = 0.5f64;
        let nx = (2.0 * hx / step).ceil() as i32;
        let nz = (2.0 * hz / step).ceil() as i32;
        let r = 0.5 * step;
        for i in 0..=nx {
            for j in 0..=nz {
                if i != 0 && i != nx && j != 0 && j != nz {
                    continue;
                }
                let lx = -hx + 2.0 * hx * i as f64 / nx.max(1) as f64;
                let lz = -hz + 2.0 * hz * j as f64 / nz.max(1) as f64;
                let wx = b.center.x as f64 + c * lx + s * lz;
                let wz = b.center.z as f64 - s * lx + c * lz;
                if !self.free(wx, wz, r) {
                    return false;
                }
            }
        }
        // The centre too (large boxes over a path).
        self.free(b.center.x as f64, b.center.z as f64, 0.0)
    }
}

fn side_point(p: (f64, f64, f64), lateral: f64, ahead: f64) -> (f64, f64) {
    let (x, z, yaw) = p;
    // Heading (sin yaw, cos yaw); left of heading = (cos yaw, -sin yaw) with y up... left is
    // heading × up = (cos, 0, -sin) rotated: use left = (cos yaw, -sin yaw).
    let (fx, fz) = (yaw.sin(), yaw.cos());
    let (lx, lz) = (fz, -fx);
    (x + lateral * lx + ahead * fx, z + lateral * lz + ahead * fz)
}

fn surface(rng: &mut Rng, ch: &Challenges) -> (Material, Label) {
    let s = rng.next_u32();
    let r = rng.next_f64();
    if r < 0.5 * ch.low_texture as f64 {
        return (Material::LowTexture(s), Label::LowTexture);
    }
    if r > 1.0 - 0.4 * ch.repetitive as f64 {
        return (Material::Repetitive(s), Label::Repetitive);
    }
    let m = match rng.below(3) {
        0 => Material::Brick(s),
        1 => Material::Plaster(s),
        _ => Material::Wood(s),
    };
    (m, Label::None)
}

/// Builds the scene of a street around the path.
pub fn street(motion: &Motion, ch: &Challenges, duration_s: f64, rng: &mut Rng) -> Scene {
    let path = motion.path_points(1.0);
    let pl = Placer {
        path: &path,
        clearance: CAR_CLEARANCE_M,
    };
    let mut objs = Vec::new();
    let mut k = 0usize;
    while k < path.len() {
        let p = path[k];
        let yaw = p.2 as f32;
        for side in [-1.0f64, 1.0] {
            // Facade.
            if rng.next_f64() < 0.85 {
                let w = rng.uniform(8.0, 20.0);
                let dpt = rng.uniform(6.0, 14.0);
                let h = rng.uniform(6.0, 22.0) as f32;
                let off = rng.uniform(7.0, 12.0);
                let (cx, cz) = side_point(p, side * (off + dpt / 2.0), 0.0);
                let b = BoxShape::new(
                    V3::new(cx as f32, h / 2.0, cz as f32),
                    V3::new((dpt / 2.0) as f32, h / 2.0, (w / 2.0) as f32),
                    yaw,
                );
                if pl.free_box(&b) {
                    let (m, label) = surface(rng, ch);
                    objs.push(Object {
                        shape: Shape::Box(b),
                        material: m,
                        label,
                    });
                    // Posters on the facade's street face.
                    if label == Label::None {
                        for _ in 0..rng.below(4) {
                            let pw = rng.uniform(1.0, 3.0);
                            let ph = rng.uniform(1.0, 2.5) as f32;
                            let along = rng.uniform(-w / 2.0 + pw, w / 2.0 - pw);
                            let (px, pz) = side_point(p, side * (off - 0.04), along);
                            let pb = BoxShape::new(
                                V3::new(px as f32, rng.uniform(1.5, 4.5) as f32, pz as f32),
                                V3::new(0.05, ph / 2.0, (pw / 2.0) as f32),
                                yaw,
                            );
                            if pl.free_box(&pb) {
                                objs.push(Object {
                                    shape: Shape::Box(pb),
                                    material: Material::Poster(rng.next_u32()),
                                    label: Label::None,
                                });
                            }
                        }
                    }
                }
            }
            // Tree.
            if rng.next_f64() < 0.45 {
                let off = rng.uniform(4.0, 6.0);
                let (tx, tz) = side_point(p, side * off, rng.uniform(-3.0, 3.0));
                let crown_r = rng.uniform(1.3, 2.4) as f32;
                if pl.free(tx, tz, crown_r as f64) {
                    let s = rng.next_u32();
                    objs.push(Object {
                        shape: Shape::Box(BoxShape::new(
                            V3::new(tx as f32, 1.8, tz as f32),
                            V3::new(0.15, 1.8, 0.15),
                            0.0,
                        )),
                        material: Material::Bark(s),
                        label: Label::None,
                    });
                    objs.push(Object {
                        shape: Shape::Sphere(V3::new(tx as f32, 3.4 + crown_r, tz as f32), crown_r),
                        material: Material::Foliage(s),
                        label: Label::None,
                    });
                }
            }
            // Parked car or bins.
            if rng.next_f64() < 0.35 {
                let off = rng.uniform(3.6, 4.6);
                let (cx, cz) = side_point(p, side * off, rng.uniform(-4.0, 4.0));
                let b = BoxShape::new(
                    V3::new(cx as f32, 0.75, cz as f32),
                    V3::new(0.9, 0.75, 2.15),
                    yaw,
                );
                if pl.free_box(&b) {
                    objs.push(Object {
                        shape: Shape::Box(b),
                        material: Material::Vehicle(rng.next_u32()),
                        label: Label::None,
                    });
                }
            } else if rng.next_f64() < 0.3 {
                let off = rng.uniform(3.5, 5.0);
                let (cx, cz) = side_point(p, side * off, rng.uniform(-4.0, 4.0));
                let h = rng.uniform(0.4, 1.2) as f32;
                let b = BoxShape::new(
                    V3::new(cx as f32, h, cz as f32),
                    V3::new(h * 0.6, h, h * 0.6),
                    rng.uniform(0.0, 3.0) as f32,
                );
                if pl.free_box(&b) {
                    objs.push(Object {
                        shape: Shape::Box(b),
                        material: Material::Wood(rng.next_u32()),
                        label: Label::None,
                    });
                }
            }
        }
        k += rng.uniform(9.0, 20.0) as usize;
    }
    let dynamics = dynamic_objects(motion, ch, duration_s, rng);
    Scene::new(objs, dynamics, None, rng.next_u32())
}

/// Builds a room around the robot's path.
pub fn room(motion: &Motion, ch: &Challenges, duration_s: f64, rng: &mut Rng) -> Scene {
    let path = motion.path_points(0.25);
    let pl = Placer {
        path: &path,
        clearance: ROBOT_CLEARANCE_M,
    };
    let (mut x0, mut x1, mut z0, mut z1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for &(x, z, _) in &path {
        x0 = x0.min(x);
        x1 = x1.max(x);
        z0 = z0.min(z);
        z1 = z1.max(z);
    }
    let m = ROOM_MARGIN_M;
    let (x0, x1, z0, z1) = (x0 - m, x1 + m, z0 - m, z1 + m);
    let (cx, cz) = (((x0 + x1) / 2.0) as f32, ((z0 + z1) / 2.0) as f32);
    let (hx, hz) = (((x1 - x0) / 2.0) as f32, ((z1 - z0) / 2.0) as f32);
    let hh = ROOM_HEIGHT_M / 2.0;
    let mut objs = Vec::new();
    let walls = [
        (V3::new(cx, hh, z0 as f32 - 0.1), V3::new(hx + 0.2, hh, 0.1)),
        (V3::new(cx, hh, z1 as f32 + 0.1), V3::new(hx + 0.2, hh, 0.1)),
        (V3::new(x0 as f32 - 0.1, hh, cz), V3::new(0.1, hh, hz + 0.2)),
        (V3::new(x1 as f32 + 0.1, hh, cz), V3::new(0.1, hh, hz + 0.2)),
    ];
    for (c, h) in walls {
        let (mat, label) = surface(rng, ch);
        objs.push(Object {
            shape: Shape::Box(BoxShape::new(c, h, 0.0)),
            material: mat,
            label,
        });
        // Posters along the wall.
        let along_x = h.x > h.z;
        let len = if along_x { h.x } else { h.z } as f64;
        let n = (len / 1.5) as usize;
        for i in 0..n {
            if rng.next_f64() > 0.7 {
                continue;
            }
            let a = -len
                + 1.0
                + (2.0 * len - 2.0) * (i as f64 + rng.uniform(0.2, 0.8)) / n.max(1) as f64;
            let (pw, ph) = (rng.uniform(0.4, 1.2) as f32, rng.uniform(0.4, 1.0) as f32);
            let y = rng.uniform(0.3, 2.2) as f32;
            let (pc, phalf) = if along_x {
                let zf = if c.z < cz { c.z + h.z } else { c.z - h.z };
                (V3::new(c.x + a as f32, y, zf), V3::new(pw, ph, 0.02))
            } else {
                let xf = if c.x < cx { c.x + h.x } else { c.x - h.x };
                (V3::new(xf, y, c.z + a as f32), V3::new(0.02, ph, pw))
            };
            objs.push(Object {
                shape: Shape::Box(BoxShape::new(pc, phalf, 0.0)),
                material: Material::Poster(rng.next_u32()),
                label: Label::None,
            });
        }
    }
    // Furniture: crates, tables, shelves, pillars.
    let area = (x1 - x0) * (z1 - z0);
    let n = (area / 6.0) as usize + 8;
    for _ in 0..n * 4 {
        if objs.len() > n + 40 {
            break;
        }
        let x = rng.uniform(x0 + 0.5, x1 - 0.5);
        let z = rng.uniform(z0 + 0.5, z1 - 0.5);
        let kind = rng.below(4);
        let (half, mat) = match kind {
            0 => (
                V3::new(0.3, 0.3, 0.3) * rng.uniform(0.8, 1.6) as f32,
                Material::Wood(rng.next_u32()),
            ),
            1 => (V3::new(0.7, 0.38, 0.4), Material::Wood(rng.next_u32())),
            2 => (V3::new(0.25, 0.9, 0.6), Material::Plaster(rng.next_u32())),
            _ => (V3::new(0.2, hh, 0.2), Material::Brick(rng.next_u32())),
        };
        let b = BoxShape::new(
            V3::new(x as f32, half.y, z as f32),
            half,
            rng.uniform(0.0, core::f64::consts::PI) as f32,
        );
        if pl.free_box(&b) {
            let (mat, label) = if kind == 2 && rng.next_f64() < 0.5 * ch.repetitive as f64 {
                (Material::Repetitive(rng.next_u32()), Label::Repetitive)
            } else {
                (mat, Label::None)
            };
            objs.push(Object {
                shape: Shape::Box(b),
                material: mat,
                label,
            });
        }
    }
    let dynamics = dynamic_objects(motion, ch, duration_s, rng);
    Scene::new(objs, dynamics, Some(ROOM_HEIGHT_M), rng.next_u32())
}

/// Dynamic objects: pedestrians and cars crossing ahead of the camera, vehicles or people
/// moving ahead of it along its path (these fill much of the view).
fn dynamic_objects(
    motion: &Motion,
    ch: &Challenges,
    duration_s: f64,
    rng: &mut Rng,
) -> Vec<Dynamic> {
    let mut out = Vec::new();
    if ch.dynamic <= 0.0 {
        return out;
    }
    let car = motion.vehicle == Vehicle::Car;
    let n = (ch.dynamic as f64 * duration_s / if car { 5.0 } else { 8.0 }).ceil() as usize;
    for _ in 0..n {
        let tc = rng.uniform(1.0, duration_s);
        let (x, z, yaw) = motion.ground_at(tc);
        let v_cam = (motion.arc_at(tc + 0.5) - motion.arc_at(tc - 0.5)).max(0.0);
        let r = rng.next_f64();
        let (fx, fz) = (yaw.sin(), yaw.cos());
        let (lx, lz) = (fz, -fx);
        if r < 0.45 {
            // Pedestrian crossing ahead; crossing time leaves the camera 1.5 s margin.
            let speed = rng.uniform(1.0, 1.8);
            let d = (1.6 * v_cam + if car { 3.0 } else { 1.5 }).max(if car { 6.0 } else { 2.0 });
            let dir = if rng.next_f64() < 0.5 { 1.0 } else { -1.0 };
            let (px, pz) = (x + d * fx, z + d * fz);
            let v = V3::new((dir * speed * lx) as f32, 0.0, (dir * speed * lz) as f32);
            let span = 7.0 / speed;
            out.push(Dynamic {
                half: V3::new(0.25, 0.87, 0.18),
                mover: Mover::Linear {
                    p0: V3::new(px as f32, 0.87, pz as f32) - v * span as f32,
                    v,
                    t0: tc - span,
                    t1: tc + span,
                    yaw: (yaw + dir * core::f64::consts::FRAC_PI_2) as f32,
                },
                material: Material::Clothing(rng.next_u32()),
            });
        } else if r < 0.75 && car {
            // Car crossing ahead.
            let speed = rng.uniform(6.0, 10.0);
            let d = (0.8 * v_cam + 6.0).max(10.0);
            let dir = if rng.next_f64() < 0.5 { 1.0 } else { -1.0 };
            let (px, pz) = (x + d * fx, z + d * fz);
            let v = V3::new((dir * speed * lx) as f32, 0.0, (dir * speed * lz) as f32);
            let span = 40.0 / speed;
            out.push(Dynamic {
                half: V3::new(0.9, 0.75, 2.2),
                mover: Mover::Linear {
                    p0: V3::new(px as f32, 0.75, pz as f32) - v * span as f32,
                    v,
                    t0: tc - span,
                    t1: tc + span,
                    yaw: (yaw + dir * core::f64::consts::FRAC_PI_2) as f32,
                },
                material: Material::Vehicle(rng.next_u32()),
            });
        } else {
            // Something moving ahead along the path: a truck (car) or a person (robot).
            let dur = rng.uniform(4.0, 10.0);
            let (half, gap, lat, mat) = if car {
                (
                    V3::new(1.3, 1.9, 6.0),
                    rng.uniform(10.0, 16.0),
                    rng.uniform(-0.5, 0.5),
                    Material::Vehicle(rng.next_u32()),
                )
            } else {
                (
                    V3::new(0.25, 0.87, 0.18),
                    rng.uniform(1.5, 2.5),
                    rng.uniform(-0.2, 0.2),
                    Material::Clothing(rng.next_u32()),
                )
            };
            out.push(Dynamic {
                half,
                mover: Mover::Lead {
                    gap_m: gap,
                    lateral_m: lat,
                    t0: tc,
                    t1: tc + dur,
                },
                material: mat,
            });
        }
    }
    out
}
