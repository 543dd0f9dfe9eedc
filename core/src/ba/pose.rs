//! Pose-only optimisation: the camera pose from fixed 3-D points (tracking), as ORB-SLAM2's
//! `PoseOptimization`.
//!
//! [`PoseConfig::rounds`] rounds (4) of [`PoseConfig::iterations_per_round`] LM iterations (10),
//! each round restarting from the initial pose and optimising over the observations that the
//! previous round classified as inliers (all of them in round 0). After each round every
//! observation's χ² is re-evaluated at the round's pose against the *unscaled* gates
//! [`CHI2_STEREO_95`] / [`CHI2_MONO_95`] (outliers can come back). The Huber kernel (per
//! observation δ, see [`crate::ba::robust`]) is on for the first [`PoseConfig::robust_rounds`]
//! rounds (3) and off after. The run stops early when fewer than [`PoseConfig::min_inliers`]
//! (10) inliers remain — ORB-SLAM2 tests the total edge count there, which never changes inside
//! the loop; the inlier count is what that check is meant to guard.
//!
//! Outputs: the pose of the last round, the inlier flag and final χ² of every observation (at the
//! final pose; `+∞` for a point behind the camera), which the training labels need.
//!
//! Memory: none beyond the caller's slices and a few 6×6 matrices on the stack.

use super::observation::{chi2, inv_sigma2_for_level, linearize, residual, Measurement};
use super::robust::{chi2_95, huber_delta, kernel};
use super::{BaError, TrustRegion, INITIAL_TRUST_RADIUS, MIN_RELATIVE_DECREASE};
use crate::camera::StereoCamera;
use crate::geometry::Se3;
use crate::math::{self, Real};
use nalgebra::{Matrix6, Vector3, Vector6};

pub use super::robust::{CHI2_MONO_95, CHI2_STEREO_95};

/// Fewest observations pose optimisation accepts (ORB-SLAM2 returns below 3 correspondences).
pub const MIN_POSE_OBSERVATIONS: u32 = 3;
/// Inliers below which the rounds stop early (ORB-SLAM2's 10 edges).
pub const MIN_POSE_INLIERS: u32 = 10;

/// One 3-D point measured in the current frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseObservation<T: Real> {
    /// The map point, world frame, m.
    pub point_world: Vector3<T>,
    /// Its measurement in the current frame.
    pub measurement: Measurement<T>,
    /// Information `1/σ²` of the measurement.
    pub inv_sigma2: T,
    /// Huber threshold δ on the Mahalanobis norm.
    pub huber_delta: T,
}

impl<T: Real> PoseObservation<T> {
    /// An observation at pyramid `level` with costmap quality `quality` (1 = introspection off):
    /// `1/σ² = 1.2^(−2·level)`, `δ = sqrt(χ²₀.₉₅(dof))·q`.
    pub fn new(
        point_world: Vector3<T>,
        measurement: Measurement<T>,
        level: u8,
        quality: T,
    ) -> Self {
        Self {
            point_world,
            measurement,
            inv_sigma2: inv_sigma2_for_level(level),
            huber_delta: huber_delta(measurement.dof(), quality),
        }
    }
}

/// Settings of pose-only optimisation (defaults: ORB-SLAM2).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseConfig {
    /// Rounds, each restarting from the initial pose (4).
    pub rounds: u8,
    /// LM iterations per round (10).
    pub iterations_per_round: u8,
    /// Rounds with the Huber kernel on; later rounds run without it (3: the last round is plain).
    pub robust_rounds: u8,
    /// Stop after a round that leaves fewer inliers than this (10).
    pub min_inliers: u32,
}

impl Default for PoseConfig {
    fn default() -> Self {
        Self {
            rounds: 4,
            iterations_per_round: 10,
            robust_rounds: 3,
            min_inliers: MIN_POSE_INLIERS,
        }
    }
}

/// Counters of one pose optimisation.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct PoseStats {
    /// Rounds run.
    pub rounds: u8,
    /// LM iterations (damped solves) over all rounds.
    pub iterations: u32,
    /// Accepted LM steps over all rounds.
    pub accepted_steps: u32,
    /// Inliers after the last round.
    pub inliers: u32,
    /// `½Σρ` over all observations at the initial pose (robust kernel on).
    pub initial_cost: f64,
    /// `½Σρ` of the last round's LM over its observations, at its final pose.
    pub final_cost: f64,
}

/// The optimised pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseResult<T: Real> {
    /// The camera pose after the last round.
    pub cam_from_world: Se3<T>,
    /// Observations classified as inliers after the last round.
    pub inliers: u32,
    /// Counters.
    pub stats: PoseStats,
}

fn validate<T: Real>(cam_from_world: &Se3<T>, obs: &[PoseObservation<T>]) -> Result<(), BaError> {
    if !cam_from_world.is_finite() {
        return Err(BaError::NotFinite {
            what: "initial pose",
            index: 0,
        });
    }
    for (i, o) in obs.iter().enumerate() {
        let index = i as u32;
        if !(o.point_world.iter().all(|&x| math::is_finite(x))
            && o.measurement.is_finite()
            && math::is_finite(o.inv_sigma2)
            && math::is_finite(o.huber_delta))
        {
            return Err(BaError::NotFinite {
                what: "pose observation",
                index,
            });
        }
        if o.inv_sigma2 < T::zero() || o.huber_delta < T::zero() {
            return Err(BaError::InvalidWeight { index });
        }
    }
    Ok(())
}

/// `½Σρ` over the active observations, `None` if one of them is behind the camera.
fn cost<T: Real>(
    cam: &StereoCamera<T>,
    pose: &Se3<T>,
    obs: &[PoseObservation<T>],
    active: &[bool],
    robust: bool,
) -> Option<T> {
    let mut c = T::zero();
    for (o, _) in obs.iter().zip(active).filter(|(_, &a)| a) {
        let r = residual(cam, pose, &o.point_world, &o.measurement)?;
        c += kernel(chi2(&r, o.inv_sigma2), o.huber_delta, robust).rho;
    }
    Some(c * T::lit(0.5))
}

/// Gauss–Newton system `(H, g)` of the active observations at `pose` (IRLS-weighted).
fn normal_equations<T: Real>(
    cam: &StereoCamera<T>,
    pose: &Se3<T>,
    obs: &[PoseObservation<T>],
    active: &[bool],
    robust: bool,
) -> (Matrix6<T>, Vector6<T>) {
    let mut h = Matrix6::zeros();
    let mut g = Vector6::zeros();
    for (o, _) in obs.iter().zip(active).filter(|(_, &a)| a) {
        let Some(lin) = linearize(cam, pose, &o.point_world, &o.measurement) else {
            continue;
        };
        let w =
            kernel(chi2(&lin.residual, o.inv_sigma2), o.huber_delta, robust).weight * o.inv_sigma2;
        let jt = lin.d_res_d_pose.transpose();
        h += jt * lin.d_res_d_pose * w;
        g += jt * lin.residual * w;
    }
    (h, g)
}

/// LM from `start` over the active observations; returns the pose, its cost and the counts.
fn levenberg_marquardt<T: Real>(
    cam: &StereoCamera<T>,
    start: &Se3<T>,
    obs: &[PoseObservation<T>],
    active: &[bool],
    robust: bool,
    iterations: u8,
    stats: &mut PoseStats,
) -> (Se3<T>, T) {
    let mut pose = *start;
    // Active observations behind the start pose were excluded by the caller; a start that
    // still fails is returned unchanged.
    let Some(mut c) = cost(cam, &pose, obs, active, robust) else {
        return (pose, T::zero());
    };
    let (mut h, mut g) = normal_equations(cam, &pose, obs, active, robust);
    let mut tr = TrustRegion::new(T::lit(INITIAL_TRUST_RADIUS));
    for _ in 0..iterations {
        stats.iterations += 1;
        let mut a = h;
        let mut d = Vector6::zeros();
        for i in 0..6 {
            d[i] = tr.damping(h[(i, i)]);
            a[(i, i)] += d[i];
        }
        let step = a.cholesky().map(|ch| ch.solve(&(-g)));
        let mut accepted = false;
        if let Some(delta) = step {
            let model = (-g.dot(&delta) + delta.component_mul(&d).dot(&delta)) * T::lit(0.5);
            let trial = Se3::exp(&delta) * pose;
            if let Some(new_c) = cost(cam, &trial, obs, active, robust) {
                if model > T::zero() && math::is_finite(new_c) {
                    let rho = (c - new_c) / model;
                    if rho > T::lit(MIN_RELATIVE_DECREASE) {
                        pose = trial;
                        c = new_c;
                        tr.accept(rho);
                        (h, g) = normal_equations(cam, &pose, obs, active, robust);
                        stats.accepted_steps += 1;
                        accepted = true;
                    }
                }
            }
        }
        if !accepted && !tr.reject() {
            break;
        }
    }
    (pose, c)
}

/// Optimises `cam_from_world` against fixed points; writes each observation's final χ² and
/// inlier flag into `out_chi2` / `out_inlier` (at least `observations.len()` long).
///
/// Errors: invalid input ([`BaError::NotFinite`], [`BaError::InvalidWeight`]), short outputs,
/// no observation, or fewer than [`MIN_POSE_OBSERVATIONS`] in front of the initial pose. A run
/// that ends with few inliers is not an error: the caller judges `inliers` (tracking needs ≥ 10).
pub fn optimize_pose<T: Real>(
    camera: &StereoCamera<T>,
    cam_from_world_init: &Se3<T>,
    observations: &[PoseObservation<T>],
    config: &PoseConfig,
    out_chi2: &mut [T],
    out_inlier: &mut [bool],
) -> Result<PoseResult<T>, BaError> {
    let n = observations.len();
    if out_chi2.len() < n || out_inlier.len() < n {
        return Err(BaError::OutputTooShort);
    }
    if config.rounds == 0 {
        return Err(BaError::InvalidConfig);
    }
    validate(cam_from_world_init, observations)?;
    let chi2_out = &mut out_chi2[..n];
    let inlier = &mut out_inlier[..n];
    // Round 0 optimises over every observation in front of the initial pose.
    let mut usable = 0u32;
    for (o, f) in observations.iter().zip(inlier.iter_mut()) {
        *f = residual(camera, cam_from_world_init, &o.point_world, &o.measurement).is_some();
        usable += u32::from(*f);
    }
    if usable == 0 {
        return Err(BaError::NoObservations);
    }
    if usable < MIN_POSE_OBSERVATIONS {
        return Err(BaError::TooFewObservations {
            usable,
            needed: MIN_POSE_OBSERVATIONS,
        });
    }
    let mut stats = PoseStats {
        initial_cost: cost(camera, cam_from_world_init, observations, inlier, true)
            .map_or(f64::INFINITY, |c| c.to_f64()),
        ..PoseStats::default()
    };
    let mut pose = *cam_from_world_init;
    let mut inliers = usable;
    for round in 0..config.rounds {
        let robust = round < config.robust_rounds;
        // Each round restarts from the initial pose: an inlier of the last round's pose that
        // is behind the initial pose sits this round out (the classification after the round
        // re-tests every observation, so it can come back).
        for (o, f) in observations.iter().zip(inlier.iter_mut()) {
            *f = *f
                && residual(camera, cam_from_world_init, &o.point_world, &o.measurement).is_some();
        }
        let (p, c) = levenberg_marquardt(
            camera,
            cam_from_world_init,
            observations,
            inlier,
            robust,
            config.iterations_per_round,
            &mut stats,
        );
        pose = p;
        stats.final_cost = c.to_f64();
        stats.rounds = round + 1;
        inliers = classify(camera, &pose, observations, chi2_out, inlier);
        if inliers < config.min_inliers {
            break;
        }
    }
    stats.inliers = inliers;
    Ok(PoseResult {
        cam_from_world: pose,
        inliers,
        stats,
    })
}

/// χ² of every observation at `pose` and its inlier flag against the unscaled gates.
fn classify<T: Real>(
    cam: &StereoCamera<T>,
    pose: &Se3<T>,
    obs: &[PoseObservation<T>],
    chi2_out: &mut [T],
    inlier: &mut [bool],
) -> u32 {
    let mut count = 0;
    for ((o, c), f) in obs.iter().zip(chi2_out.iter_mut()).zip(inlier.iter_mut()) {
        *c = match residual(cam, pose, &o.point_world, &o.measurement) {
            Some(r) => chi2(&r, o.inv_sigma2),
            None => T::lit(f64::INFINITY),
        };
        *f = *c <= chi2_95::<T>(o.measurement.dof());
        count += u32::from(*f);
    }
    count
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use std::{vec, vec::Vec};

    fn cam<T: Real>() -> StereoCamera<T> {
        StereoCamera::new(
            T::lit(718.856),
            T::lit(718.856),
            T::lit(607.1928),
            T::lit(185.2157),
            T::lit(0.537_165),
        )
        .unwrap()
    }

    /// Points in front of `truth`, observed with pixel noise `sigma_px`; the first
    /// `n_outliers` get a gross error of 20–60 px.
    fn scene(
        truth: &Se3<f64>,
        n: usize,
        sigma_px: f64,
        n_outliers: usize,
        seed: u64,
    ) -> Vec<(Vector3<f64>, Measurement<f64>, bool)> {
        let c = cam::<f64>();
        let mut rng = Rng::new(seed);
        let world_from_cam = truth.inverse();
        (0..n)
            .map(|i| {
                let p_cam = Vector3::new(
                    rng.uniform(-12.0, 12.0),
                    rng.uniform(-3.0, 3.0),
                    rng.uniform(4.0, 40.0),
                );
                let z = c.project_stereo(&p_cam).unwrap();
                let mut m = z + Vector3::new(rng.normal(), rng.normal(), rng.normal()) * sigma_px;
                let outlier = i < n_outliers;
                if outlier {
                    let e = rng.uniform(20.0, 60.0);
                    let a = rng.uniform(0.0, core::f64::consts::TAU);
                    m += Vector3::new(e * math::cos(a), e * math::sin(a), e * math::cos(a));
                }
                let meas = if i % 5 == 4 {
                    Measurement::Mono { u: m.x, v: m.y }
                } else {
                    Measurement::Stereo {
                        u_l: m.x,
                        v: m.y,
                        u_r: m.z,
                    }
                };
                (world_from_cam.act(&p_cam), meas, outlier)
            })
            .collect()
    }

    fn truth() -> Se3<f64> {
        Se3::exp(&Vector6::new(0.3, -0.1, 2.0, 0.02, -0.05, 0.01))
    }

    fn perturbed() -> Se3<f64> {
        Se3::exp(&Vector6::new(0.08, -0.05, 0.15, 0.01, 0.012, -0.008)) * truth()
    }

    #[test]
    fn recovers_pose_and_flags_outliers() {
        let t = truth();
        let s = scene(&t, 150, 1.0, 30, 7);
        let obs: Vec<_> = s
            .iter()
            .map(|(p, m, _)| PoseObservation::new(*p, *m, 0, 1.0))
            .collect();
        let mut chi2 = vec![0.0; obs.len()];
        let mut inl = vec![false; obs.len()];
        let r = optimize_pose(
            &cam(),
            &perturbed(),
            &obs,
            &PoseConfig::default(),
            &mut chi2,
            &mut inl,
        )
        .unwrap();
        let err = (r.cam_from_world * t.inverse()).log();
        assert!(err.fixed_rows::<3>(0).norm() < 0.02, "{err:?}");
        assert!(err.fixed_rows::<3>(3).norm() < 1e-3, "{err:?}");
        let caught = s
            .iter()
            .zip(&inl)
            .filter(|((_, _, o), &i)| *o && !i)
            .count();
        let lost = s
            .iter()
            .zip(&inl)
            .filter(|((_, _, o), &i)| !*o && !i)
            .count();
        assert_eq!(caught, 30);
        assert!(lost < 12, "{lost} good observations rejected");
        assert_eq!(r.inliers as usize, inl.iter().filter(|&&i| i).count());
        assert_eq!(r.stats.rounds, 4);
        for ((c, f), o) in chi2.iter().zip(&inl).zip(&obs) {
            assert_eq!(*f, *c <= chi2_95::<f64>(o.measurement.dof()));
        }
    }

    #[test]
    fn per_observation_delta_beats_uniform_delta() {
        // A share of the observations comes from an unreliable region (a consistent shift, as
        // from a moving object); the costmap gives them q = 0.05. Cases: 30 % shifted by 3 px
        // (near the gate, where the kernel matters most), 50 % shifted by 12 px.
        let t = truth();
        let c = cam::<f64>();
        for (n_bad, shift) in [(60usize, 3.0), (100, 12.0)] {
            let mut s = scene(&t, 200, 1.0, 0, 13);
            for (_, m, bad) in s.iter_mut().take(n_bad) {
                *bad = true;
                match m {
                    Measurement::Stereo { u_l, u_r, .. } => {
                        *u_l += shift;
                        *u_r += shift;
                    }
                    Measurement::Mono { u, .. } => *u += shift,
                }
            }
            let solve = |obs: &[PoseObservation<f64>]| {
                let (mut x2, mut inl) = (vec![0.0; obs.len()], vec![false; obs.len()]);
                let r = optimize_pose(
                    &c,
                    &perturbed(),
                    obs,
                    &PoseConfig::default(),
                    &mut x2,
                    &mut inl,
                )
                .unwrap();
                (r.cam_from_world * t.inverse()).log().norm()
            };
            let with_q = |q_bad: f64| -> Vec<_> {
                s.iter()
                    .map(|(p, m, bad)| {
                        PoseObservation::new(*p, *m, 0, if *bad { q_bad } else { 1.0 })
                    })
                    .collect()
            };
            // The same frame without the shifted observations: the noise floor.
            let clean: Vec<_> = s[n_bad..]
                .iter()
                .map(|(p, m, _)| PoseObservation::new(*p, *m, 0, 1.0))
                .collect();
            let floor = solve(&clean);
            let (uniform, informed) = (solve(&with_q(1.0)), solve(&with_q(0.05)));
            assert!(
                informed < 0.5 * uniform,
                "{n_bad} shifted by {shift}: per-observation {informed} vs uniform {uniform}"
            );
            assert!(
                informed < 1.6 * floor,
                "{n_bad} shifted by {shift}: per-observation {informed} vs floor {floor}"
            );
        }
    }

    #[test]
    fn stops_early_below_ten_inliers() {
        let t = truth();
        let s = scene(&t, 12, 0.5, 5, 17);
        let obs: Vec<_> = s
            .iter()
            .map(|(p, m, _)| PoseObservation::new(*p, *m, 0, 1.0))
            .collect();
        let (mut x2, mut inl) = (vec![0.0; 12], vec![false; 12]);
        let r = optimize_pose(
            &cam(),
            &perturbed(),
            &obs,
            &PoseConfig::default(),
            &mut x2,
            &mut inl,
        )
        .unwrap();
        assert!(r.inliers < 10);
        assert_eq!(r.stats.rounds, 1);
        assert_eq!(r.stats.iterations, 10);
    }

    #[test]
    fn f32_matches_f64() {
        let t = truth();
        let s = scene(&t, 120, 1.0, 10, 11);
        let obs64: Vec<_> = s
            .iter()
            .map(|(p, m, _)| PoseObservation::new(*p, *m, 1, 1.0))
            .collect();
        let obs32: Vec<_> = s
            .iter()
            .map(|(p, m, _)| PoseObservation::new(p.cast::<f32>(), m.cast::<f32>(), 1, 1.0f32))
            .collect();
        let (mut c64, mut i64_) = (vec![0.0; 120], vec![false; 120]);
        let (mut c32, mut i32_) = (vec![0.0f32; 120], vec![false; 120]);
        let cfg = PoseConfig::default();
        let r64 = optimize_pose(&cam(), &perturbed(), &obs64, &cfg, &mut c64, &mut i64_).unwrap();
        let r32 = optimize_pose(
            &cam(),
            &perturbed().cast::<f32>(),
            &obs32,
            &cfg,
            &mut c32,
            &mut i32_,
        )
        .unwrap();
        let d = (r32.cam_from_world.cast::<f64>() * r64.cam_from_world.inverse()).log();
        assert!(d.fixed_rows::<3>(0).norm() < 1e-4, "{d:?}");
        assert!(d.fixed_rows::<3>(3).norm() < 1e-5, "{d:?}");
        assert_eq!(i64_, i32_);
    }

    #[test]
    fn degenerate_inputs_never_panic() {
        let c = cam::<f32>();
        let init = Se3::identity();
        let cfg = PoseConfig::default();
        let (mut x2, mut inl) = ([0.0f32; 8], [false; 8]);
        assert_eq!(
            optimize_pose(&c, &init, &[], &cfg, &mut x2, &mut inl).unwrap_err(),
            BaError::NoObservations
        );
        let behind = PoseObservation::new(
            Vector3::new(0.0, 0.0, -5.0),
            Measurement::Mono { u: 600.0, v: 180.0 },
            0,
            1.0,
        );
        assert_eq!(
            optimize_pose(&c, &init, &[behind; 8], &cfg, &mut x2, &mut inl).unwrap_err(),
            BaError::NoObservations
        );
        let mut nan = behind;
        nan.point_world.x = f32::NAN;
        assert!(matches!(
            optimize_pose(&c, &init, &[nan], &cfg, &mut x2, &mut inl),
            Err(BaError::NotFinite { .. })
        ));
        assert_eq!(
            optimize_pose(&c, &init, &[behind; 8], &cfg, &mut x2[..2], &mut inl).unwrap_err(),
            BaError::OutputTooShort
        );
        // All outliers: a valid run whose result says so.
        let far = PoseObservation::new(
            Vector3::new(0.0, 0.0, 10.0),
            Measurement::Stereo {
                u_l: 100.0,
                v: 10.0,
                u_r: 400.0,
            },
            0,
            0.0,
        );
        let r = optimize_pose(&c, &init, &[far; 8], &cfg, &mut x2, &mut inl).unwrap();
        assert_eq!(r.inliers, 0);
        assert!(r.cam_from_world.is_finite());
        assert!(inl.iter().all(|&f| !f));
    }
}
