//! Camera motion of a synthetic sequence: a smooth ground path (car-like or robot-like) plus
//! vibration, as a function of time.
//!
//! The path is integrated once at [`MOTION_DT_S`] from analytic speed and yaw-rate profiles
//! (random sums of sines plus turn events, all from the seed); poses at any time interpolate the
//! samples linearly, and vibration (pitch, roll, height) is analytic. Motion blur asks for poses
//! between frames, dynamic objects that follow the path ask for poses by arc length.

use ivslam_core::geometry::{Se3, So3};
use ivslam_core::math;
use ivslam_core::rng::Rng;
use nalgebra::{Matrix3, Vector3};

/// Integration step of the path, s.
pub const MOTION_DT_S: f64 = 0.01;

/// What moves the camera.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum Vehicle {
    /// A car on a street: 4–11 m/s, turns of ±90°, camera 1.65 m high (KITTI).
    Car,
    /// A ground robot indoors: 0.2–1.1 m/s, turns in place, camera 0.5 m high.
    Robot,
}

#[derive(Clone, Copy, Debug)]
struct Sine {
    amp: f64,
    omega: f64,
    phase: f64,
}

fn sines(rng: &mut Rng, n: usize, amp: f64, period_lo: f64, period_hi: f64) -> Vec<Sine> {
    (0..n)
        .map(|_| Sine {
            amp: amp * rng.uniform(0.5, 1.0) / n as f64,
            omega: 2.0 * core::f64::consts::PI / rng.uniform(period_lo, period_hi),
            phase: rng.uniform(0.0, 2.0 * core::f64::consts::PI),
        })
        .collect()
}

fn eval(s: &[Sine], t: f64) -> f64 {
    s.iter()
        .map(|w| w.amp * math::sin(w.omega * t + w.phase))
        .sum()
}

/// A turn: yaw changes by `angle` over `[t0, t0 + dur]` with a sin² rate profile.
#[derive(Clone, Copy, Debug)]
struct Turn {
    t0: f64,
    dur: f64,
    angle: f64,
}

impl Turn {
    /// (yaw rate, weight in [0, 1]) at t.
    fn at(&self, t: f64) -> (f64, f64) {
        if t < self.t0 || t > self.t0 + self.dur {
            return (0.0, 0.0);
        }
        let x = (t - self.t0) / self.dur;
        let s = math::sin(core::f64::consts::PI * x);
        let w = s * s;
        // ∫ sin²(πx) dx over [0,1] = 1/2.
        (self.angle * 2.0 * w / self.dur, w)
    }
}

#[derive(Clone, Copy, Debug)]
struct Sample {
    x: f64,
    z: f64,
    yaw: f64,
    arc: f64,
}

/// The camera motion of one sequence.
#[derive(Clone, Debug)]
pub struct Motion {
    /// Vehicle type.
    pub vehicle: Vehicle,
    samples: Vec<Sample>,
    height_m: f64,
    pitch_rad: f64,
    vib_pitch: Vec<Sine>,
    vib_roll: Vec<Sine>,
    vib_height: Vec<Sine>,
}

impl Motion {
    /// Generates a path of `duration_s` from `rng`.
    pub fn generate(vehicle: Vehicle, duration_s: f64, rng: &mut Rng) -> Self {
        let (v_base, v_var, yaw_amp, turn_gap, turn_dur, turn_speed) = match vehicle {
            Vehicle::Car => (7.5, 2.5, 0.10, (14.0, 30.0), (4.0, 6.0), 4.5),
            Vehicle::Robot => (0.65, 0.3, 0.30, (8.0, 18.0), (3.0, 5.0), 0.08),
        };
        let speed_sines = sines(rng, 3, v_var, 6.0, 25.0);
        let yaw_sines = sines(rng, 3, yaw_amp, 6.0, 30.0);
        let mut turns = Vec::new();
        let mut t = rng.uniform(turn_gap.0 * 0.5, turn_gap.1);
        while t < duration_s {
            let dur = rng.uniform(turn_dur.0, turn_dur.1);
            let sign = if rng.next_f64() < 0.5 { -1.0 } else { 1.0 };
            let angle = match vehicle {
                Vehicle::Car => sign * core::f64::consts::FRAC_PI_2 * rng.uniform(0.8, 1.1),
                Vehicle::Robot => sign * rng.uniform(0.8, 2.4),
            };
            turns.push(Turn { t0: t, dur, angle });
            t += dur + rng.uniform(turn_gap.0, turn_gap.1);
        }
        let n = (duration_s / MOTION_DT_S).ceil() as usize + 2;
        let mut samples = Vec::with_capacity(n);
        let yaw0 = rng.uniform(-core::f64::consts::PI, core::f64::consts::PI);
        let mut s = Sample {
            x: 0.0,
            z: 0.0,
            yaw: yaw0,
            arc: 0.0,
        };
        let state = |t: f64| {
            let mut rate = eval(&yaw_sines, t);
            let mut w_turn: f64 = 0.0;
            for tr in &turns {
                let (r, w) = tr.at(t);
                rate += r;
                w_turn = w_turn.max(w);
            }
            let v_free = (v_base + eval(&speed_sines, t)).max(0.3 * v_base);
            let v = v_free * (1.0 - w_turn) + turn_speed * w_turn;
            // Start smoothly from rest-ish (first 2 s ramp from 40 %).
            let ramp = (0.4 + 0.3 * t).min(1.0);
            (v * ramp, rate)
        };
        for i in 0..n {
            samples.push(s);
            let t = i as f64 * MOTION_DT_S;
            let (v0, r0) = state(t);
            let (v1, r1) = state(t + MOTION_DT_S);
            let yaw1 = s.yaw + 0.5 * (r0 + r1) * MOTION_DT_S;
            let ym = 0.5 * (s.yaw + yaw1);
            let d = 0.5 * (v0 + v1) * MOTION_DT_S;
            s = Sample {
                x: s.x + d * math::sin(ym),
                z: s.z + d * math::cos(ym),
                yaw: yaw1,
                arc: s.arc + d,
            };
        }
        let (height_m, pitch_deg, vib) = match vehicle {
            Vehicle::Car => (1.65, -1.5, 1.0),
            Vehicle::Robot => (0.5, -6.0, 0.6),
        };
        let deg = core::f64::consts::PI / 180.0;
        Self {
            vehicle,
            samples,
            height_m,
            pitch_rad: pitch_deg * deg,
            vib_pitch: sines(rng, 3, 0.35 * deg * vib, 0.25, 0.9),
            vib_roll: sines(rng, 3, 0.25 * deg * vib, 0.3, 1.2),
            vib_height: sines(rng, 2, 0.012 * vib, 0.3, 0.8),
        }
    }

    fn sample_at(&self, t: f64) -> Sample {
        let f = (t / MOTION_DT_S).max(0.0);
        let i = (f as usize).min(self.samples.len().saturating_sub(2));
        let a = (f - i as f64).clamp(0.0, 1.0);
        let (p, q) = (self.samples[i], self.samples[i + 1]);
        let l = |x: f64, y: f64| x + a * (y - x);
        Sample {
            x: l(p.x, q.x),
            z: l(p.z, q.z),
            yaw: l(p.yaw, q.yaw),
            arc: l(p.arc, q.arc),
        }
    }

    /// Ground position (x, z) and heading (yaw, rad; 0 = +z, π/2 = +x) at time t.
    pub fn ground_at(&self, t: f64) -> (f64, f64, f64) {
        let s = self.sample_at(t);
        (s.x, s.z, s.yaw)
    }

    /// Path length travelled at time t, m.
    pub fn arc_at(&self, t: f64) -> f64 {
        self.sample_at(t).arc
    }

    /// Ground position and heading where the path length is `arc` (clamped to the path).
    pub fn ground_at_arc(&self, arc: f64) -> (f64, f64, f64) {
        let k = self.samples.partition_point(|s| s.arc < arc);
        if k == 0 {
            let s = self.samples[0];
            return (s.x, s.z, s.yaw);
        }
        if k >= self.samples.len() {
            let s = self.samples[self.samples.len() - 1];
            return (s.x, s.z, s.yaw);
        }
        let (p, q) = (self.samples[k - 1], self.samples[k]);
        let a = if q.arc > p.arc {
            (arc - p.arc) / (q.arc - p.arc)
        } else {
            0.0
        };
        (
            p.x + a * (q.x - p.x),
            p.z + a * (q.z - p.z),
            p.yaw + a * (q.yaw - p.yaw),
        )
    }

    /// Path points every `step_m` metres (for placing the scene around the path).
    pub fn path_points(&self, step_m: f64) -> Vec<(f64, f64, f64)> {
        let total = self.samples.last().map_or(0.0, |s| s.arc);
        let n = (total / step_m).floor() as usize + 1;
        (0..n)
            .map(|i| self.ground_at_arc(i as f64 * step_m))
            .collect()
    }

    /// Camera height above the ground, m.
    pub fn height_m(&self) -> f64 {
        self.height_m
    }

    /// `world_from_cam` of the left camera at time t. World: y up, ground y = 0. Camera: x right,
    /// y down, z forward.
    pub fn world_from_cam(&self, t: f64) -> Se3<f64> {
        let (x, z, yaw) = self.ground_at(t);
        let pitch = self.pitch_rad + eval(&self.vib_pitch, t);
        let roll = eval(&self.vib_roll, t);
        let h = self.height_m + eval(&self.vib_height, t);
        camera_pose(x, h, z, yaw, pitch, roll)
    }
}

/// `world_from_cam` of a camera at (x, y, z) looking along heading `yaw`, pitched up by `pitch`
/// and rolled by `roll` (rad). World y is up; camera y is down.
pub fn camera_pose(x: f64, y: f64, z: f64, yaw: f64, pitch: f64, roll: f64) -> Se3<f64> {
    let (cp, sp) = (math::cos(pitch), math::sin(pitch));
    let f = Vector3::new(cp * math::sin(yaw), sp, cp * math::cos(yaw));
    let up = Vector3::new(0.0, 1.0, 0.0);
    let r0 = f.cross(&up).normalize();
    let d0 = f.cross(&r0);
    let (cr, sr) = (math::cos(roll), math::sin(roll));
    let r = r0 * cr + d0 * sr;
    let d = d0 * cr - r0 * sr;
    let m = Matrix3::from_columns(&[r, d, f]);
    let rot = So3::from_matrix(&m).unwrap_or_default();
    Se3::new(rot, Vector3::new(x, y, z))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_frame_is_right_down_forward() {
        let p = camera_pose(0.0, 1.0, 0.0, 0.0, 0.0, 0.0);
        // Looking along +z: camera x (right) is world -x, camera y (down) is world -y.
        let r = p.rot.matrix();
        assert!((r.column(2) - Vector3::new(0.0, 0.0, 1.0)).norm() < 1e-12);
        assert!((r.column(1) - Vector3::new(0.0, -1.0, 0.0)).norm() < 1e-12);
        assert!((r.column(0) - Vector3::new(-1.0, 0.0, 0.0)).norm() < 1e-12);
        assert!((r.determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn car_path_is_smooth_and_fast_enough() {
        let mut rng = Rng::new(5);
        let m = Motion::generate(Vehicle::Car, 60.0, &mut rng);
        let len = m.arc_at(60.0);
        assert!(len > 200.0 && len < 700.0, "{len}");
        // Consecutive frames (10 Hz) never jump more than 1.2 m nor turn more than 6°.
        for i in 0..599 {
            let (a, b) = (
                m.world_from_cam(i as f64 * 0.1),
                m.world_from_cam((i + 1) as f64 * 0.1),
            );
            let rel = a.inverse() * b;
            assert!(rel.trans.norm() < 1.2, "{}", rel.trans.norm());
            assert!(rel.rot.log().norm() < 6f64.to_radians());
        }
    }
}
