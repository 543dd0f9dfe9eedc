//! Tracker tests on synthetic features: a known world of points with descriptors, seen by a
//! moving stereo camera, so the trajectory error can be checked exactly.

use super::frame::Feature;
use super::*;
use crate::rng::Rng;
use nalgebra::{Vector3, Vector6};
use std::boxed::Box;
use std::vec::Vec;

const WIDTH: usize = 320;
const HEIGHT: usize = 240;

struct World {
    points: Vec<(Vector3<f32>, Desc)>,
}

fn world(seed: u64, n: usize) -> World {
    let mut rng = Rng::new(seed);
    let mut points = Vec::new();
    for _ in 0..n {
        // A corridor: walls at x = ±6, floor/ceiling at y = ±3, along z ∈ [−5, 260].
        let z = rng.uniform(-5.0, 260.0) as f32;
        let s = rng.uniform(-1.0, 1.0) as f32;
        let p = match rng.below(4) {
            0 => Vector3::new(-6.0, 3.0 * s, z),
            1 => Vector3::new(6.0, 3.0 * s, z),
            2 => Vector3::new(6.0 * s, -3.0, z),
            _ => Vector3::new(6.0 * s, 3.0, z),
        };
        let mut d = [0u8; 32];
        for b in d.iter_mut() {
            *b = (rng.next_u32() >> 24) as u8;
        }
        points.push((p, d));
    }
    World { points }
}

fn cam() -> StereoCamera<f32> {
    StereoCamera::new(300.0, 300.0, 160.0, 120.0, 0.5).unwrap()
}

/// world_from_cam at frame k: forward 0.5 m/frame with a gentle weave.
fn truth(k: usize) -> Se3<f32> {
    let t = k as f32;
    let yaw = 0.05 * math::sin(0.1 * t);
    Se3::exp(&Vector6::new(
        0.4 * math::sin(0.07 * t),
        0.0,
        0.5 * t,
        0.0,
        yaw,
        0.0,
    ))
}

/// Fills the tracker's frame with the world seen from `world_from_cam`, with pixel noise,
/// descriptor bit flips and a fraction of gross outliers (wrong stereo / random pixels).
fn render<const F: usize, const M: usize, const W: usize>(
    t: &mut Tracker<F, M, W>,
    w: &World,
    world_from_cam: &Se3<f32>,
    rng: &mut Rng,
    outlier_rate: f64,
) -> Vec<Desc> {
    let mut descs = Vec::new();
    let c = cam();
    let cam_from_world = world_from_cam.inverse();
    let frame = t.frame_mut();
    frame.clear(WIDTH, HEIGHT);
    for (p_w, desc) in &w.points {
        let p_c = cam_from_world.act(p_w);
        if p_c.z < 1.0 {
            continue;
        }
        let Some(m) = c.project_stereo(&p_c) else {
            continue;
        };
        let mut u = m.x + rng.normal() as f32 * 0.3;
        let mut v = m.y + rng.normal() as f32 * 0.3;
        if rng.next_f32() < outlier_rate as f32 {
            u = rng.uniform(0.0, WIDTH as f64 - 1.0) as f32;
            v = rng.uniform(0.0, HEIGHT as f64 - 1.0) as f32;
        }
        if !(u >= 0.0 && v >= 0.0 && u < WIDTH as f32 && v < HEIGHT as f32) {
            continue;
        }
        let mut d = *desc;
        for _ in 0..6 {
            let bit = rng.below(256) as usize;
            d[bit / 8] ^= 1 << (bit % 8);
        }
        let stereo = p_c.z < 60.0;
        let u_r = m.z + rng.normal() as f32 * 0.3;
        let f = Feature {
            x: u,
            y: v,
            level: 0,
            angle_deg: 0.0,
            u_r: if stereo { u_r } else { -1.0 },
            depth_m: if stereo && u - u_r > 0.0 {
                c.bf() / (u - u_r)
            } else {
                0.0
            },
            cost: 0,
        };
        if frame.push(f).is_err() {
            break;
        }
        descs.push(d);
    }
    descs
}

type T = Tracker<400, 3000, 5>;

fn run(frames: usize, outlier_rate: f64, seed: u64) -> (Vec<Option<Se3<f32>>>, Stats) {
    let w = world(seed, 6000);
    let mut t: Box<T> = Box::new(T::new(cam(), Config::for_features(400)).unwrap());
    let mut rng = Rng::new(seed ^ 0xabc);
    let mut out = Vec::new();
    for k in 0..frames {
        let d = render(&mut t, &w, &truth(k), &mut rng, outlier_rate);
        let r = t
            .track_frame(&d, 1000 + k as i64 * 100_000_000, false, &mut NoProbe)
            .unwrap();
        out.push(r.world_from_cam());
    }
    (out, t.stats())
}

#[test]
fn tracks_a_corridor_without_failure() {
    let (poses, stats) = run(120, 0.05, 1);
    assert_eq!(stats.failures, 0, "{stats:?}");
    assert_eq!(stats.initializations, 1);
    assert!(stats.keyframes >= 3, "{stats:?}");
    // Relative to frame 0 (the tracker starts at identity).
    let t0 = truth(0);
    let mut worst = 0.0f32;
    for (k, p) in poses.iter().enumerate() {
        let p = p.expect("every frame has a pose");
        let gt = t0.inverse() * truth(k);
        let e = (p.inverse() * gt).log();
        worst = worst.max(Vector3::new(e[0], e[1], e[2]).norm());
    }
    // 60 m travelled, stereo up to 60 m with 0.3 px noise: require < 1 % of the distance.
    assert!(worst < 0.6, "worst position error {worst} m");
}

#[test]
fn same_input_same_bits() {
    let (a, _) = run(40, 0.05, 9);
    let (b, _) = run(40, 0.05, 9);
    assert_eq!(a, b);
}

#[test]
fn loss_is_a_failure_event_and_tracking_resumes() {
    let w = world(3, 6000);
    let empty = World { points: Vec::new() };
    let mut t: Box<T> = Box::new(T::new(cam(), Config::for_features(400)).unwrap());
    let mut rng = Rng::new(5);
    let mut statuses = Vec::new();
    for k in 0..30 {
        // Frames 10..12 see nothing (lens covered).
        let wd = if (10..12).contains(&k) { &empty } else { &w };
        let d = render(&mut t, wd, &truth(k), &mut rng, 0.0);
        let r = t.track_frame(&d, k as i64, false, &mut NoProbe).unwrap();
        statuses.push((r.status, r.failure));
    }
    assert_eq!(statuses[10], (Status::Lost, true));
    assert_eq!(statuses[11], (Status::Lost, false));
    assert_eq!(statuses[12].0, Status::Initialized);
    assert!(statuses[13..].iter().all(|s| s.0 == Status::Ok));
    assert_eq!(t.stats().failures, 1);
    assert_eq!(t.stats().initializations, 2);
}

#[test]
fn rejects_time_going_backwards_without_changing_state() {
    let w = world(4, 3000);
    let mut t: Box<T> = Box::new(T::new(cam(), Config::for_features(400)).unwrap());
    let mut rng = Rng::new(1);
    let d = render(&mut t, &w, &truth(0), &mut rng, 0.0);
    t.track_frame(&d, 100, false, &mut NoProbe).unwrap();
    let before = t.stats();
    assert!(matches!(
        t.track_frame(&d, 100, false, &mut NoProbe),
        Err(TrackError::TimeNotIncreasing { .. })
    ));
    assert_eq!(t.stats(), before);
}

#[test]
fn map_capacity_is_respected_by_eviction() {
    // A map far too small for the scene: it must evict, count and keep tracking.
    let w = world(6, 6000);
    let mut t: Box<Tracker<400, 600, 3>> =
        Box::new(Tracker::new(cam(), Config::for_features(400)).unwrap());
    let mut rng = Rng::new(2);
    for k in 0..60 {
        let d = render(&mut t, &w, &truth(k), &mut rng, 0.0);
        let r = t.track_frame(&d, k as i64, false, &mut NoProbe).unwrap();
        assert!(r.counts.map_points as usize <= 600);
    }
    let s = t.stats();
    assert_eq!(s.failures, 0, "{s:?}");
    // Every window observation refers to a live point.
    for k in 0..t.window().len() {
        for o in t.window().get(k).unwrap().obs() {
            assert!(t.map().get(o.point).is_some());
        }
    }
}
