//! Pose-only optimisation (ORB-SLAM2 `PoseOptimization`) as the tracker runs it: the camera pose
//! that best explains the matched map points, with per-observation Huber thresholds and χ²
//! outlier gates.
//!
//! Why the tracker has its own rather than [`crate::ba::optimize_pose`] (same formulation,
//! gates and round protocol): measured on the corridor test (tracking/tests.rs), the tracker
//! with `ba::optimize_pose` (f32 or f64) loses track 85 times in 120 frames, with this one never.
//! Fed the same isolated problems the two agree to ~1e-4 (twist norm); the difference builds up
//! over the tracking loop (LM damping: Marquardt-scaled diagonal there, Levenberg `λ·I` with a
//! Nielsen update here). Until that is understood the tracker keeps this solver.
//!
//! Residual of a stereo observation `r = (u_l, v, u_r) − π_s(T·p_w)` (mono: `(u, v) − π(T·p_w)`),
//! information `Ω = I/σ²(level)`, `e² = rᵀΩr`. Huber on `e` with `δ_k = sqrt(χ²₀.₉₅(dof))·q_k`
//! (DESIGN.md §6); `q_k = 0` gives weight 0 without dividing by zero. Protocol: 4 rounds × 10 LM
//! iterations, each round restarting from the initial pose; after each round every observation
//! is re-classified by the *unscaled* gate (outliers can come back); the kernel is dropped for the
//! last round; stop when fewer than 10 observations are inliers. The left perturbation
//! `T ← exp(δ)·T` of [`crate::geometry`] is used throughout.
//!
//! Fixed work: `ROUNDS × ITERATIONS` passes over at most the caller's observation slice; no
//! allocation.

use crate::camera::StereoCamera;
use crate::geometry::{d_exp_act_d_delta, Se3};
use nalgebra::{Matrix6, Vector3, Vector6};

/// χ² 95 % quantile, 2 dof (monocular observation gate; ORB-SLAM2).
pub const CHI2_MONO_95: f32 = 5.991;
/// χ² 95 % quantile, 3 dof (stereo observation gate; ORB-SLAM2).
pub const CHI2_STEREO_95: f32 = 7.815;
/// Rounds of re-classification (ORB-SLAM2).
pub const ROUNDS: usize = 4;
/// LM iterations per round (ORB-SLAM2).
pub const ITERATIONS: usize = 10;
/// Rounds run with the robust kernel; the rest without (ORB-SLAM2 drops it after round 2).
pub const ROBUST_ROUNDS: usize = 3;
/// Stop when fewer inliers than this remain (ORB-SLAM2).
pub const MIN_EDGES: usize = 10;
/// Initial LM damping relative to the largest diagonal of H (g2o's τ).
const LM_TAU: f32 = 1e-5;
/// χ² assigned to an observation whose point is behind the camera.
pub const CHI2_BEHIND: f32 = 1e6;

/// A storage filler.
pub const EMPTY_OBS: PoseObs = PoseObs {
    p_w: Vector3::new(0.0, 0.0, 0.0),
    u: 0.0,
    v: 0.0,
    u_r: -1.0,
    inv_sigma2: 1.0,
    q: 1.0,
};

/// One observation of a map point for pose optimisation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseObs {
    /// The point, world frame.
    pub p_w: Vector3<f32>,
    /// Left x, px.
    pub u: f32,
    /// Left y, px.
    pub v: f32,
    /// Right x, px; negative for a monocular observation.
    pub u_r: f32,
    /// `1/σ²` of the keypoint's level.
    pub inv_sigma2: f32,
    /// Huber scale `q ∈ [0, 1]` (1 without introspection).
    pub q: f32,
}

impl PoseObs {
    /// Whether the observation has a right-image coordinate (3 dof).
    #[inline]
    pub fn is_stereo(&self) -> bool {
        self.u_r >= 0.0
    }
    /// Degrees of freedom of the residual.
    #[inline]
    pub fn dof(&self) -> u8 {
        if self.is_stereo() {
            3
        } else {
            2
        }
    }
    /// The outlier gate (unscaled by q).
    #[inline]
    pub fn gate(&self) -> f32 {
        if self.is_stereo() {
            CHI2_STEREO_95
        } else {
            CHI2_MONO_95
        }
    }
}

/// Per-observation result.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct PoseOut {
    /// Final `e²` at the returned pose (outliers included).
    pub chi2: f32,
    /// Whether it passed the gate in the last round.
    pub inlier: bool,
}

/// Residual and its Jacobian w.r.t. the left perturbation, for one observation at `pose`.
/// Returns `None` when the point is not in front of the camera.
fn residual(
    cam: &StereoCamera<f32>,
    pose: &Se3<f32>,
    o: &PoseObs,
) -> Option<(Vector3<f32>, nalgebra::Matrix3x6<f32>)> {
    let q = pose.act(&o.p_w);
    let m = cam.project_stereo(&q)?;
    let dq = d_exp_act_d_delta(&q);
    let jp = cam.d_project_stereo_d_point(&q);
    let mut j = -(jp * dq);
    let mut r = Vector3::new(o.u - m.x, o.v - m.y, o.u_r - m.z);
    if !o.is_stereo() {
        r.z = 0.0;
        for c in 0..6 {
            j[(2, c)] = 0.0;
        }
    }
    Some((r, j))
}

/// `h += Jᵀ J · w` on the upper triangle only and `b −= Jᵀ r · w`, with the operations of the
/// full products (`(Jᵀ J)[r][c] = (J₀ᵣJ₀꜀ + J₁ᵣJ₁꜀) + J₂ᵣJ₂꜀`, then `· w`): the lower triangle
/// would hold the same bits (products commute), so the caller copies it once per iteration
/// (`fill_lower_triangle_with_upper_triangle`) instead of 15 of the 36 entries being summed
/// per observation.
#[inline(always)]
fn accumulate(
    h: &mut Matrix6<f32>,
    b: &mut Vector6<f32>,
    j: &nalgebra::Matrix3x6<f32>,
    res: &Vector3<f32>,
    w: f32,
) {
    for c in 0..6 {
        let (j0c, j1c, j2c) = (j[(0, c)], j[(1, c)], j[(2, c)]);
        for r in 0..=c {
            let jtj = j[(0, r)] * j0c + j[(1, r)] * j1c + j[(2, r)] * j2c;
            h[(r, c)] += jtj * w;
        }
        b[c] -= (j0c * res.x + j1c * res.y + j2c * res.z) * w;
    }
}

/// `e²` and the Huber cost/weight for one observation.
#[inline]
fn robust(e2: f32, delta: f32, robust: bool) -> (f32, f32) {
    if !robust || e2 <= delta * delta {
        return (e2, 1.0);
    }
    let e = crate::math::sqrt(e2);
    // e > δ ≥ 0, so e > 0.
    (2.0 * delta * e - delta * delta, delta / e)
}

/// The residual of [`residual`] without its Jacobian (the same operations, so the same bits):
/// what the cost evaluations and the gate need.
#[inline]
fn residual_only(cam: &StereoCamera<f32>, pose: &Se3<f32>, o: &PoseObs) -> Option<Vector3<f32>> {
    let q = pose.act(&o.p_w);
    let m = cam.project_stereo(&q)?;
    let mut r = Vector3::new(o.u - m.x, o.v - m.y, o.u_r - m.z);
    if !o.is_stereo() {
        r.z = 0.0;
    }
    Some(r)
}

fn chi2_at(cam: &StereoCamera<f32>, pose: &Se3<f32>, o: &PoseObs) -> f32 {
    match residual_only(cam, pose, o) {
        Some(r) => r.dot(&r) * o.inv_sigma2,
        None => CHI2_BEHIND,
    }
}

fn total_cost(
    cam: &StereoCamera<f32>,
    pose: &Se3<f32>,
    obs: &[PoseObs],
    out: &[PoseOut],
    use_kernel: bool,
) -> f32 {
    let mut c = 0.0;
    for (o, r) in obs.iter().zip(out) {
        if r.inlier {
            let d = crate::math::sqrt(o.gate()) * o.q;
            c += robust(chi2_at(cam, pose, o), d, use_kernel).0;
        }
    }
    c
}

/// Optimises `init` (cam_from_world) against `obs`; writes each observation's χ² and inlier flag
/// into `out` (same length as `obs`, extra entries ignored) and returns the pose and the number
/// of inliers. With fewer than [`MIN_EDGES`] observations the pose is returned unchanged.
pub fn optimize_pose(
    cam: &StereoCamera<f32>,
    init: &Se3<f32>,
    obs: &[PoseObs],
    out: &mut [PoseOut],
) -> (Se3<f32>, usize) {
    let n = obs.len().min(out.len());
    let (obs, out) = (&obs[..n], &mut out[..n]);
    for r in out.iter_mut() {
        *r = PoseOut {
            chi2: 0.0,
            inlier: true,
        };
    }
    let mut pose = *init;
    if n < MIN_EDGES {
        for (o, r) in obs.iter().zip(out.iter_mut()) {
            r.chi2 = chi2_at(cam, &pose, o);
            r.inlier = r.chi2 <= o.gate();
        }
        let inl = out.iter().filter(|r| r.inlier).count();
        return (pose, inl);
    }
    for round in 0..ROUNDS {
        let use_kernel = round < ROBUST_ROUNDS;
        pose = *init;
        let mut cost = total_cost(cam, &pose, obs, out, use_kernel);
        let mut lambda = -1.0f32;
        let mut nu = 2.0f32;
        for _ in 0..ITERATIONS {
            let mut h = Matrix6::<f32>::zeros();
            let mut b = Vector6::<f32>::zeros();
            for (o, r) in obs.iter().zip(out.iter()) {
                if !r.inlier {
                    continue;
                }
                let Some((res, j)) = residual(cam, &pose, o) else {
                    continue;
                };
                let e2 = res.dot(&res) * o.inv_sigma2;
                let d = crate::math::sqrt(o.gate()) * o.q;
                let (_, w) = robust(e2, d, use_kernel);
                let wi = w * o.inv_sigma2;
                accumulate(&mut h, &mut b, &j, &res, wi);
            }
            h.fill_lower_triangle_with_upper_triangle();
            if lambda < 0.0 {
                let mut m = 0.0f32;
                for k in 0..6 {
                    m = m.max(h[(k, k)]);
                }
                lambda = LM_TAU * m.max(1e-12);
            }
            let mut damped = h;
            for k in 0..6 {
                damped[(k, k)] += lambda;
            }
            let Some(chol) = damped.cholesky() else {
                lambda *= nu;
                nu *= 2.0;
                continue;
            };
            let delta = chol.solve(&b);
            if !delta.iter().all(|x| x.is_finite()) {
                break;
            }
            let cand = Se3::exp(&delta) * pose;
            let c2 = total_cost(cam, &cand, obs, out, use_kernel);
            if c2 < cost {
                // Gain ratio of the accepted step (Nielsen's update, as g2o).
                let pred = delta.dot(&(delta * lambda + b));
                let rho = if pred > 0.0 { (cost - c2) / pred } else { 1.0 };
                let t = 2.0 * rho - 1.0;
                lambda *= (1.0f32 / 3.0).max(1.0 - t * t * t);
                nu = 2.0;
                pose = Se3::new(cand.rot.normalized(), cand.trans);
                cost = c2;
            } else {
                lambda *= nu;
                nu *= 2.0;
            }
        }
        for (o, r) in obs.iter().zip(out.iter_mut()) {
            r.chi2 = chi2_at(cam, &pose, o);
            r.inlier = r.chi2 <= o.gate();
        }
        if out.iter().filter(|r| r.inlier).count() < MIN_EDGES {
            break;
        }
    }
    let inl = out.iter().filter(|r| r.inlier).count();
    (pose, inl)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    fn cam() -> StereoCamera<f32> {
        StereoCamera::new(707.0, 707.0, 601.0, 183.0, 0.537).unwrap()
    }

    fn scene(truth: &Se3<f32>, n: usize, outliers: usize, seed: u64) -> std::vec::Vec<PoseObs> {
        let c = cam();
        let mut rng = Rng::new(seed);
        let mut v = std::vec::Vec::new();
        let inv = truth.inverse();
        while v.len() < n {
            let p_c = Vector3::new(
                rng.uniform(-15.0, 15.0) as f32,
                rng.uniform(-3.0, 3.0) as f32,
                rng.uniform(4.0, 40.0) as f32,
            );
            let Some(m) = c.project_stereo(&p_c) else {
                continue;
            };
            let noise = |r: &mut Rng| r.normal() as f32 * 0.5;
            let mut o = PoseObs {
                p_w: inv.act(&p_c),
                u: m.x + noise(&mut rng),
                v: m.y + noise(&mut rng),
                u_r: m.z + noise(&mut rng),
                inv_sigma2: 1.0,
                q: 1.0,
            };
            if v.len() % 3 == 0 {
                o.u_r = -1.0;
            }
            if v.len() < outliers {
                o.u += 40.0;
                o.v -= 25.0;
            }
            v.push(o);
        }
        v
    }

    #[test]
    fn recovers_pose_and_flags_outliers() {
        let truth = Se3::exp(&Vector6::new(0.3, -0.1, 1.2, 0.02, -0.03, 0.01));
        let obs = scene(&truth, 200, 30, 7);
        let mut out = std::vec![PoseOut::default(); obs.len()];
        let (pose, inl) = optimize_pose(&cam(), &Se3::identity(), &obs, &mut out);
        let err = (pose * truth.inverse()).log();
        assert!(err.norm() < 0.01, "{err:?}");
        assert!((160..=175).contains(&inl), "{inl}");
        assert!(out[..30].iter().all(|r| !r.inlier && r.chi2 > 100.0));
        // Reported χ² is the one at the final pose.
        for (o, r) in obs.iter().zip(&out) {
            assert!((chi2_at(&cam(), &pose, o) - r.chi2).abs() <= 1e-3 * r.chi2.max(1.0));
        }
    }

    #[test]
    fn zero_quality_contributes_nothing_and_few_edges_keep_pose() {
        let truth = Se3::exp(&Vector6::new(0.1, 0.0, 0.5, 0.0, 0.01, 0.0));
        let mut obs = scene(&truth, 60, 20, 3);
        for o in obs[..20].iter_mut() {
            o.q = 0.0;
        }
        let mut out = std::vec![PoseOut::default(); obs.len()];
        let (pose, _) = optimize_pose(&cam(), &Se3::identity(), &obs, &mut out);
        assert!((pose * truth.inverse()).log().norm() < 0.02);
        let init = Se3::exp(&Vector6::new(0.5, 0.0, 0.0, 0.0, 0.0, 0.0));
        let (p, _) = optimize_pose(&cam(), &init, &obs[..5], &mut out);
        assert_eq!(p, init);
    }
}
