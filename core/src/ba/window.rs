//! The sliding-window bundle adjustment: keyframe poses and landmarks jointly, landmarks
//! eliminated by the Schur complement, in fixed memory.
//!
//! ## Problem
//!
//! Keyframes ([`Keyframe`]: `cam_from_world` and a `fixed` flag), points (world frame) and
//! observations ([`WindowObservation`]: keyframe index, point index, measurement, `1/σ²`, Huber
//! δ). The window's keyframes are free; older keyframes that see window points are added with
//! `fixed = true` (they constrain the points and fix the gauge). Capacities are const
//! parameters: `KF` keyframe slots (free + fixed), `P` points, `O` observations;
//! [`crate::preset`] sizes them per target. A point may be seen at most `KF` times.
//!
//! ## Algorithm
//!
//! Levenberg–Marquardt (see [`crate::ba`]) on `F = ½ Σ ρ_k(e²_k)`. Each iteration builds, point
//! by point, the damped 3×3 point block `V_j`, the 6×3 pose–point blocks `W_aj` and eliminates the
//! point: `S = (H_cc + D_c) − Σ_j W_j V_j⁻¹ W_jᵀ`, `b = −g_c + Σ_j W_j V_j⁻¹ g_j`. `S` is a dense
//! block matrix over the free keyframes (`6F × 6F`, F ≤ KF), factorised by a blocked Cholesky
//! on its 6×6 blocks; the points follow by back-substitution `δp_j = V_j⁻¹(−g_j − W_jᵀ δc)`.
//! Nothing per observation is stored between passes: the second pass re-linearises (memory is
//! scarcer than flops on the boards). Points whose damped block is not positive definite are
//! left unchanged that iteration (counted in [`WindowStats::points_skipped`]).
//!
//! [`WindowConfig::default`] is ORB-SLAM2's local BA: [`ROBUST_ITERATIONS`] (5) iterations with
//! the kernel, then observations with `χ² > χ²₀.₉₅` (not scaled by q) or non-positive depth are
//! dropped, then [`FINAL_ITERATIONS`] (10) without the kernel; after the last iteration every
//! observation's χ² and outlier flag are recomputed by the same test (ORB-SLAM2 erases those
//! observations from the map). [`WindowConfig::converge`] instead runs the robust cost to
//! convergence with Ceres' tolerances (the `ivslam ba` tool and the Ceres comparison).
//!
//! ## Invariants and degenerate input
//!
//! Inputs are validated when added (indices in range, values finite, weights ≥ 0). Observations
//! behind their camera at the start are excluded and flagged. No usable observation is
//! [`BaError::NoObservations`]; every keyframe fixed optimises only the points; a step that puts a
//! used observation behind its camera is rejected. Nothing panics and nothing allocates.
//!
//! ## Precision
//!
//! `f32` on the boards, `f64` in the host tool; the measurement behind the choice is in
//! [`crate::ba`] and BENCHMARKS.md.
//!
//! ## Memory
//!
//! `size_of::<WindowBa<T, KF, P, O>>()` ≈ `O·(|obs| + |T| + 5) + P·(2·3|T| + 8) + 36|T|·KF²`
//! plus small per-keyframe tables; `ivslam audit` prints the preset sizes (Qvga, f32: 163 KiB).
//! The stack holds two `KF`-entry point blocks (≈ 74·KF bytes in f32).

use super::observation::{chi2, inv_sigma2_for_level, linearize, residual, Measurement};
use super::robust::{chi2_95, huber_delta, kernel};
use super::{BaError, Termination, TrustRegion, INITIAL_TRUST_RADIUS, MIN_RELATIVE_DECREASE};
use crate::camera::StereoCamera;
use crate::geometry::Se3;
use crate::math::{self, Real};
use nalgebra::{Matrix3, Matrix6, Matrix6x3, Vector3, Vector6};

/// Robust LM iterations before outlier removal (ORB-SLAM2 local BA).
pub const ROBUST_ITERATIONS: u32 = 5;
/// LM iterations without the kernel after outlier removal (ORB-SLAM2 local BA).
pub const FINAL_ITERATIONS: u32 = 10;
/// Ceres' function tolerance used by [`WindowConfig::converge`] (shared/data/ba/README.md).
pub const CONVERGE_FUNCTION_TOLERANCE: f64 = 1e-8;
/// Ceres' gradient tolerance used by [`WindowConfig::converge`].
pub const CONVERGE_GRADIENT_TOLERANCE: f64 = 1e-12;
/// Ceres' parameter tolerance used by [`WindowConfig::converge`].
pub const CONVERGE_PARAMETER_TOLERANCE: f64 = 1e-10;

/// Marks a keyframe without a column in the reduced system.
const NOT_FREE: u16 = u16::MAX;

/// A keyframe of the problem.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Keyframe<T: Real> {
    /// Its pose.
    pub cam_from_world: Se3<T>,
    /// Held fixed (outside the window, or the gauge keyframe).
    pub fixed: bool,
}

/// One measurement of a point by a keyframe.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WindowObservation<T: Real> {
    /// Index of the keyframe (order of [`WindowBa::add_keyframe`]).
    pub keyframe: u16,
    /// Index of the point (order of [`WindowBa::add_point`]).
    pub point: u32,
    /// The measurement.
    pub measurement: Measurement<T>,
    /// Information `1/σ²`.
    pub inv_sigma2: T,
    /// Huber threshold δ on the Mahalanobis norm.
    pub huber_delta: T,
}

impl<T: Real> WindowObservation<T> {
    /// An observation at pyramid `level` with costmap quality `quality` (1 = introspection
    /// off): `1/σ² = 1.2^(−2·level)`, `δ = sqrt(χ²₀.₉₅(dof))·q`.
    pub fn new(
        keyframe: u16,
        point: u32,
        measurement: Measurement<T>,
        level: u8,
        quality: T,
    ) -> Self {
        Self {
            keyframe,
            point,
            measurement,
            inv_sigma2: inv_sigma2_for_level(level),
            huber_delta: huber_delta(measurement.dof(), quality),
        }
    }
}

/// The iteration schedule.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WindowConfig<T> {
    /// LM iterations with the Huber kernel.
    pub robust_iterations: u32,
    /// Drop χ²-gate failures and points behind a camera after the robust iterations.
    pub remove_outliers: bool,
    /// LM iterations without the kernel after outlier removal.
    pub final_iterations: u32,
    /// Stop when `|ΔF| ≤ tol·F` after an accepted step (0 = off).
    pub function_tolerance: T,
    /// Stop when the largest gradient entry is ≤ tol (0 = off).
    pub gradient_tolerance: T,
    /// Stop when `‖δ‖ ≤ tol·(‖x‖ + tol)` (0 = off).
    pub parameter_tolerance: T,
}

impl<T: Real> Default for WindowConfig<T> {
    /// ORB-SLAM2's local BA schedule: 5 robust, outlier removal, 10 plain; fixed counts.
    fn default() -> Self {
        Self {
            robust_iterations: ROBUST_ITERATIONS,
            remove_outliers: true,
            final_iterations: FINAL_ITERATIONS,
            function_tolerance: T::zero(),
            gradient_tolerance: T::zero(),
            parameter_tolerance: T::zero(),
        }
    }
}

impl<T: Real> WindowConfig<T> {
    /// The robust cost to convergence (Ceres' tolerances), at most `max_iterations`, no outlier
    /// removal.
    pub fn converge(max_iterations: u32) -> Self {
        Self {
            robust_iterations: max_iterations,
            remove_outliers: false,
            final_iterations: 0,
            function_tolerance: T::lit(CONVERGE_FUNCTION_TOLERANCE),
            gradient_tolerance: T::lit(CONVERGE_GRADIENT_TOLERANCE),
            parameter_tolerance: T::lit(CONVERGE_PARAMETER_TOLERANCE),
        }
    }

    fn valid(&self) -> bool {
        [
            self.function_tolerance,
            self.gradient_tolerance,
            self.parameter_tolerance,
        ]
        .iter()
        .all(|&t| t >= T::zero() && math::is_finite(t))
    }
}

/// Counters of one solve.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct WindowStats {
    /// LM iterations (damped solves, accepted or not), all stages.
    pub iterations: u32,
    /// Accepted steps.
    pub accepted_steps: u32,
    /// `½Σρ` with the kernel at the start.
    pub initial_cost: f64,
    /// `½Σρ` with the kernel after the robust stage.
    pub robust_cost: f64,
    /// `½Σρ` of the last stage run (plain `½Σe²` if the final stage ran), at the end.
    pub final_cost: f64,
    /// Free keyframes (columns of the reduced system / 6).
    pub free_keyframes: u32,
    /// Observations excluded at the start because their point was behind the camera.
    pub behind_camera: u32,
    /// Observations flagged as outliers at the end.
    pub outliers: u32,
    /// Point updates skipped because the damped point block was not positive definite.
    pub points_skipped: u32,
    /// Why the last stage stopped.
    pub termination: Termination,
}

/// A point's eliminated block: damped `V_j`, `g_j`, and its free pose–point blocks.
struct PointBlock<T: Real, const KF: usize> {
    v: Matrix3<T>,
    g: Vector3<T>,
    w: [Matrix6x3<T>; KF],
    col: [u16; KF],
    n: usize,
    used: usize,
}

impl<T: Real, const KF: usize> PointBlock<T, KF> {
    fn new() -> Self {
        Self {
            v: Matrix3::zeros(),
            g: Vector3::zeros(),
            w: [Matrix6x3::zeros(); KF],
            col: [0; KF],
            n: 0,
            used: 0,
        }
    }
}

/// The sliding-window BA problem and solver, all storage inline (see the module docs).
pub struct WindowBa<T: Real, const KF: usize, const P: usize, const O: usize> {
    keyframes: heapless::Vec<Keyframe<T>, KF>,
    points: heapless::Vec<Vector3<T>, P>,
    observations: heapless::Vec<WindowObservation<T>, O>,
    outlier: [bool; O],
    chi2: [T; O],
    // Observations grouped by point (counting sort, stable).
    order: [u32; O],
    point_start: [u32; P],
    point_count: [u32; P],
    // Reduced system over free keyframes: lower blocks s[i][j], i ≥ j.
    free_col: [u16; KF],
    s: [[Matrix6<T>; KF]; KF],
    rhs: [Vector6<T>; KF],
    grad: [Vector6<T>; KF],
    damp: [Vector6<T>; KF],
    step: [Vector6<T>; KF],
    pose_backup: heapless::Vec<Se3<T>, KF>,
    point_backup: [Vector3<T>; P],
}

macro_rules! impl_const_new {
    ($t:ty) => {
        impl<const KF: usize, const P: usize, const O: usize> WindowBa<$t, KF, P, O> {
            /// An empty problem as a `const fn`, so a firmware can hold the solver in a
            /// `static` (the generic [`WindowBa::new`] cannot be `const`).
            pub const fn new_const() -> Self {
                const Z6: Matrix6<$t> =
                    Matrix6::from_array_storage(nalgebra::ArrayStorage([[0.0; 6]; 6]));
                const V6: Vector6<$t> =
                    Vector6::from_array_storage(nalgebra::ArrayStorage([[0.0; 6]; 1]));
                const V3: Vector3<$t> =
                    Vector3::from_array_storage(nalgebra::ArrayStorage([[0.0; 3]; 1]));
                Self {
                    keyframes: heapless::Vec::new(),
                    points: heapless::Vec::new(),
                    observations: heapless::Vec::new(),
                    outlier: [false; O],
                    chi2: [0.0; O],
                    order: [0; O],
                    point_start: [0; P],
                    point_count: [0; P],
                    free_col: [NOT_FREE; KF],
                    s: [[Z6; KF]; KF],
                    rhs: [V6; KF],
                    grad: [V6; KF],
                    damp: [V6; KF],
                    step: [V6; KF],
                    pose_backup: heapless::Vec::new(),
                    point_backup: [V3; P],
                }
            }
        }
    };
}
impl_const_new!(f32);
impl_const_new!(f64);

impl<T: Real, const KF: usize, const P: usize, const O: usize> Default for WindowBa<T, KF, P, O> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T: Real, const KF: usize, const P: usize, const O: usize> WindowBa<T, KF, P, O> {
    /// An empty problem. Large instances should be built in place (the host builds them on its
    /// core-stack thread); a firmware uses the `const fn` `new_const` (f32 and f64) for a
    /// `static`.
    pub fn new() -> Self {
        Self {
            keyframes: heapless::Vec::new(),
            points: heapless::Vec::new(),
            observations: heapless::Vec::new(),
            outlier: [false; O],
            chi2: [T::zero(); O],
            order: [0; O],
            point_start: [0; P],
            point_count: [0; P],
            free_col: [NOT_FREE; KF],
            s: [[Matrix6::zeros(); KF]; KF],
            rhs: [Vector6::zeros(); KF],
            grad: [Vector6::zeros(); KF],
            damp: [Vector6::zeros(); KF],
            step: [Vector6::zeros(); KF],
            pose_backup: heapless::Vec::new(),
            point_backup: [Vector3::zeros(); P],
        }
    }

    /// Empties the problem (capacity kept).
    pub fn clear(&mut self) {
        self.keyframes.clear();
        self.points.clear();
        self.observations.clear();
    }

    /// Adds a keyframe; returns its index.
    pub fn add_keyframe(&mut self, cam_from_world: Se3<T>, fixed: bool) -> Result<u16, BaError> {
        let index = self.keyframes.len() as u32;
        if !cam_from_world.is_finite() {
            return Err(BaError::NotFinite {
                what: "keyframe pose",
                index,
            });
        }
        if self.keyframes.len() >= usize::from(NOT_FREE) {
            return Err(BaError::CapacityExceeded {
                what: "keyframe",
                capacity: u32::from(NOT_FREE),
            });
        }
        self.keyframes
            .push(Keyframe {
                cam_from_world,
                fixed,
            })
            .map_err(|_| BaError::CapacityExceeded {
                what: "keyframe",
                capacity: KF as u32,
            })?;
        Ok(index as u16)
    }

    /// Adds a point (world frame); returns its index.
    pub fn add_point(&mut self, point_world: Vector3<T>) -> Result<u32, BaError> {
        let index = self.points.len() as u32;
        if !point_world.iter().all(|&x| math::is_finite(x)) {
            return Err(BaError::NotFinite {
                what: "point",
                index,
            });
        }
        self.points
            .push(point_world)
            .map_err(|_| BaError::CapacityExceeded {
                what: "point",
                capacity: P as u32,
            })?;
        Ok(index)
    }

    /// Adds an observation of an existing point by an existing keyframe; returns its index.
    pub fn add_observation(&mut self, obs: WindowObservation<T>) -> Result<u32, BaError> {
        let index = self.observations.len() as u32;
        if usize::from(obs.keyframe) >= self.keyframes.len()
            || obs.point as usize >= self.points.len()
        {
            return Err(BaError::IndexOutOfRange { index });
        }
        if !(obs.measurement.is_finite()
            && math::is_finite(obs.inv_sigma2)
            && math::is_finite(obs.huber_delta))
        {
            return Err(BaError::NotFinite {
                what: "observation",
                index,
            });
        }
        if obs.inv_sigma2 < T::zero() || obs.huber_delta < T::zero() {
            return Err(BaError::InvalidWeight { index });
        }
        self.observations
            .push(obs)
            .map_err(|_| BaError::CapacityExceeded {
                what: "observation",
                capacity: O as u32,
            })?;
        Ok(index)
    }

    /// The keyframes (optimised in place by [`Self::solve`]).
    pub fn keyframes(&self) -> &[Keyframe<T>] {
        &self.keyframes
    }
    /// The points (optimised in place).
    pub fn points(&self) -> &[Vector3<T>] {
        &self.points
    }
    /// The observations.
    pub fn observations(&self) -> &[WindowObservation<T>] {
        &self.observations
    }
    /// Outlier flag of every observation after the last [`Self::solve`].
    pub fn outliers(&self) -> &[bool] {
        &self.outlier[..self.observations.len()]
    }
    /// χ² of every observation after the last [`Self::solve`] (`+∞` behind the camera).
    pub fn chi2(&self) -> &[T] {
        &self.chi2[..self.observations.len()]
    }

    /// `½Σρ` over the observations not flagged as outliers (kernel on or off), or `None` if one
    /// of them is behind its camera.
    pub fn cost(&self, camera: &StereoCamera<T>, robust: bool) -> Option<T> {
        let mut c = T::zero();
        for (o, _) in self
            .observations
            .iter()
            .zip(self.outlier.iter())
            .filter(|(_, &out)| !out)
        {
            let pose = &self.keyframes[usize::from(o.keyframe)].cam_from_world;
            let r = residual(camera, pose, &self.points[o.point as usize], &o.measurement)?;
            c += kernel(chi2(&r, o.inv_sigma2), o.huber_delta, robust).rho;
        }
        Some(c * T::lit(0.5))
    }

    /// Optimises the free keyframes and all points under `config`; the problem's values are
    /// updated in place, [`Self::outliers`] and [`Self::chi2`] describe the result.
    pub fn solve(
        &mut self,
        camera: &StereoCamera<T>,
        config: &WindowConfig<T>,
    ) -> Result<WindowStats, BaError> {
        if !config.valid() {
            return Err(BaError::InvalidConfig);
        }
        self.group_by_point()?;
        let mut stats = WindowStats::default();
        let mut free = 0u16;
        for (k, col) in self.keyframes.iter().zip(self.free_col.iter_mut()) {
            *col = if k.fixed {
                NOT_FREE
            } else {
                free += 1;
                free - 1
            };
        }
        stats.free_keyframes = u32::from(free);
        // Exclude what cannot be projected at the start.
        let mut usable = 0u32;
        for (i, o) in self.observations.iter().enumerate() {
            let pose = &self.keyframes[usize::from(o.keyframe)].cam_from_world;
            let ok =
                residual(camera, pose, &self.points[o.point as usize], &o.measurement).is_some();
            self.outlier[i] = !ok;
            usable += u32::from(ok);
        }
        stats.behind_camera = self.observations.len() as u32 - usable;
        if usable == 0 {
            return Err(BaError::NoObservations);
        }
        stats.initial_cost = self
            .cost(camera, true)
            .map_or(f64::INFINITY, |c| c.to_f64());
        stats.termination =
            self.levenberg_marquardt(camera, true, config.robust_iterations, config, &mut stats);
        stats.robust_cost = self
            .cost(camera, true)
            .map_or(f64::INFINITY, |c| c.to_f64());
        stats.final_cost = stats.robust_cost;
        if config.remove_outliers {
            self.classify(camera);
        }
        if config.final_iterations > 0 {
            self.exclude_unprojectable(camera);
            stats.termination = self.levenberg_marquardt(
                camera,
                false,
                config.final_iterations,
                config,
                &mut stats,
            );
            stats.final_cost = self
                .cost(camera, false)
                .map_or(f64::INFINITY, |c| c.to_f64());
        }
        stats.outliers = self.classify(camera);
        Ok(stats)
    }

    /// Flags observations whose point is not in front of their camera now.
    fn exclude_unprojectable(&mut self, camera: &StereoCamera<T>) {
        for (o, out) in self.observations.iter().zip(self.outlier.iter_mut()) {
            let pose = &self.keyframes[usize::from(o.keyframe)].cam_from_world;
            *out = *out
                || residual(camera, pose, &self.points[o.point as usize], &o.measurement).is_none();
        }
    }

    /// χ² of every observation and its outlier flag (gate unscaled by q, or behind camera).
    fn classify(&mut self, camera: &StereoCamera<T>) -> u32 {
        let mut outliers = 0;
        for (i, o) in self.observations.iter().enumerate() {
            let pose = &self.keyframes[usize::from(o.keyframe)].cam_from_world;
            let c = match residual(camera, pose, &self.points[o.point as usize], &o.measurement) {
                Some(r) => chi2(&r, o.inv_sigma2),
                None => T::lit(f64::INFINITY),
            };
            self.chi2[i] = c;
            let out = !(c <= chi2_95::<T>(o.measurement.dof()));
            self.outlier[i] = out;
            outliers += u32::from(out);
        }
        outliers
    }

    /// Stable counting sort of the observations by point.
    fn group_by_point(&mut self) -> Result<(), BaError> {
        let np = self.points.len();
        self.point_count[..np].fill(0);
        for o in self.observations.iter() {
            self.point_count[o.point as usize] += 1;
        }
        let mut start = 0u32;
        for j in 0..np {
            if self.point_count[j] as usize > KF {
                return Err(BaError::TooManyObservationsOfPoint { point: j as u32 });
            }
            self.point_start[j] = start;
            start += self.point_count[j];
            self.point_count[j] = 0;
        }
        for (i, o) in self.observations.iter().enumerate() {
            let j = o.point as usize;
            self.order[(self.point_start[j] + self.point_count[j]) as usize] = i as u32;
            self.point_count[j] += 1;
        }
        Ok(())
    }

    /// Linearises point `j`'s used observations; with `accumulate`, adds their pose blocks,
    /// gradients and Hessian diagonals into the reduced system.
    fn point_block(
        &mut self,
        camera: &StereoCamera<T>,
        j: usize,
        robust: bool,
        accumulate: bool,
        block: &mut PointBlock<T, KF>,
    ) {
        block.v = Matrix3::zeros();
        block.g = Vector3::zeros();
        block.n = 0;
        block.used = 0;
        let start = self.point_start[j] as usize;
        let end = start + self.point_count[j] as usize;
        let point = self.points[j];
        for &oi in &self.order[start..end] {
            let oi = oi as usize;
            if self.outlier[oi] {
                continue;
            }
            let o = &self.observations[oi];
            let kf = usize::from(o.keyframe);
            let Some(lin) = linearize(
                camera,
                &self.keyframes[kf].cam_from_world,
                &point,
                &o.measurement,
            ) else {
                continue;
            };
            let w = kernel(chi2(&lin.residual, o.inv_sigma2), o.huber_delta, robust).weight
                * o.inv_sigma2;
            if !(w > T::zero()) {
                continue;
            }
            block.used += 1;
            let jpt = lin.d_res_d_point.transpose();
            block.v += jpt * lin.d_res_d_point * w;
            block.g += jpt * lin.residual * w;
            let col = self.free_col[kf];
            if col == NOT_FREE {
                continue;
            }
            let jct = lin.d_res_d_pose.transpose();
            if accumulate {
                let c = usize::from(col);
                let h = jct * lin.d_res_d_pose * w;
                self.s[c][c] += h;
                self.grad[c] += jct * lin.residual * w;
                for i in 0..6 {
                    self.damp[c][i] += h[(i, i)];
                }
            }
            block.w[block.n] = jct * lin.d_res_d_point * w;
            block.col[block.n] = col;
            block.n += 1;
        }
    }

    /// One LM stage; returns why it stopped.
    fn levenberg_marquardt(
        &mut self,
        camera: &StereoCamera<T>,
        robust: bool,
        iterations: u32,
        config: &WindowConfig<T>,
        stats: &mut WindowStats,
    ) -> Termination {
        let Some(mut cost) = self.cost(camera, robust) else {
            return Termination::TrustRegionCollapsed;
        };
        let mut tr = TrustRegion::new(T::lit(INITIAL_TRUST_RADIUS));
        let nf = stats.free_keyframes as usize;
        let np = self.points.len();
        let mut block = PointBlock::new();
        let mut fresh = true;
        for _ in 0..iterations {
            stats.iterations += 1;
            // --- Build and reduce the damped system. ---
            for i in 0..nf {
                for jb in 0..=i {
                    self.s[i][jb] = Matrix6::zeros();
                }
                self.rhs[i] = Vector6::zeros();
                self.grad[i] = Vector6::zeros();
                self.damp[i] = Vector6::zeros();
            }
            let mut max_grad = T::zero();
            for j in 0..np {
                self.point_block(camera, j, robust, true, &mut block);
                if block.used == 0 {
                    continue;
                }
                for i in 0..3 {
                    let a = math::abs(block.g[i]);
                    if a > max_grad {
                        max_grad = a;
                    }
                }
                let Some(v_inv) = damped_inverse(&block.v, &tr) else {
                    continue;
                };
                for a in 0..block.n {
                    let ca = usize::from(block.col[a]);
                    let va = block.w[a] * v_inv;
                    self.rhs[ca] += va * block.g;
                    for b in 0..block.n {
                        let cb = usize::from(block.col[b]);
                        if ca >= cb {
                            self.s[ca][cb] -= va * block.w[b].transpose();
                        }
                    }
                }
            }
            for c in 0..nf {
                for i in 0..6 {
                    let a = math::abs(self.grad[c][i]);
                    if a > max_grad {
                        max_grad = a;
                    }
                    let d = tr.damping(self.damp[c][i]);
                    self.damp[c][i] = d;
                    self.s[c][c][(i, i)] += d;
                }
                self.rhs[c] -= self.grad[c];
            }
            if fresh
                && config.gradient_tolerance > T::zero()
                && max_grad <= config.gradient_tolerance
            {
                stats.iterations -= 1;
                return Termination::GradientTolerance;
            }
            // --- Solve, back-substitute, evaluate. ---
            let solved = self.solve_reduced(nf);
            let mut accepted = false;
            if solved {
                let (model, step_sq, x_sq) =
                    self.apply_step(camera, robust, nf, &tr, &mut stats.points_skipped);
                let new_cost = self.cost(camera, robust);
                if config.parameter_tolerance > T::zero() {
                    let tol = config.parameter_tolerance;
                    if math::sqrt(step_sq) <= tol * (math::sqrt(x_sq) + tol) {
                        self.restore();
                        return Termination::ParameterTolerance;
                    }
                }
                if let Some(nc) = new_cost {
                    if model > T::zero() && math::is_finite(nc) {
                        let rho = (cost - nc) / model;
                        if rho > T::lit(MIN_RELATIVE_DECREASE) {
                            accepted = true;
                            stats.accepted_steps += 1;
                            tr.accept(rho);
                            let decrease = cost - nc;
                            cost = nc;
                            if config.function_tolerance > T::zero()
                                && decrease <= config.function_tolerance * cost
                            {
                                return Termination::FunctionTolerance;
                            }
                        }
                    }
                }
                if !accepted {
                    self.restore();
                }
            }
            fresh = accepted;
            if !accepted && !tr.reject() {
                return Termination::TrustRegionCollapsed;
            }
        }
        Termination::Budget
    }

    /// Blocked Cholesky of `s` (lower blocks) and the solve `s·step = rhs`; `false` if `s` is
    /// not positive definite.
    fn solve_reduced(&mut self, nf: usize) -> bool {
        for j in 0..nf {
            let mut a = self.s[j][j];
            for k in 0..j {
                a -= self.s[j][k] * self.s[j][k].transpose();
            }
            let Some(ch) = a.cholesky() else {
                return false;
            };
            let l = ch.l();
            self.s[j][j] = l;
            for i in (j + 1)..nf {
                let mut b = self.s[i][j];
                for k in 0..j {
                    b -= self.s[i][k] * self.s[j][k].transpose();
                }
                // s[i][j] = b·L⁻ᵀ  ⇔  L·s[i][j]ᵀ = bᵀ.
                let Some(x) = l.solve_lower_triangular(&b.transpose()) else {
                    return false;
                };
                self.s[i][j] = x.transpose();
            }
        }
        // Forward: L y = rhs.
        for j in 0..nf {
            let mut y = self.rhs[j];
            for k in 0..j {
                y -= self.s[j][k] * self.step[k];
            }
            let Some(y) = self.s[j][j].solve_lower_triangular(&y) else {
                return false;
            };
            self.step[j] = y;
        }
        // Backward: Lᵀ x = y.
        for j in (0..nf).rev() {
            let mut y = self.step[j];
            for i in (j + 1)..nf {
                y -= self.s[i][j].transpose() * self.step[i];
            }
            let Some(x) = self.s[j][j].tr_solve_lower_triangular(&y) else {
                return false;
            };
            self.step[j] = x;
        }
        self.step[..nf]
            .iter()
            .all(|v| v.iter().all(|&x| math::is_finite(x)))
    }

    /// Back-substitutes the points, applies the step to points and free poses (keeping
    /// backups); returns the model decrease, `‖δ‖²` and `‖x‖²` (points and pose translations:
    /// the scale the parameter tolerance is relative to).
    fn apply_step(
        &mut self,
        camera: &StereoCamera<T>,
        robust: bool,
        nf: usize,
        tr: &TrustRegion<T>,
        points_skipped: &mut u32,
    ) -> (T, T, T) {
        let half = T::lit(0.5);
        let mut model = T::zero();
        let mut step_sq = T::zero();
        let mut x_sq = T::zero();
        let mut block = PointBlock::new();
        // Points first: their blocks are linearised at the current (old) poses.
        for j in 0..self.points.len() {
            self.point_backup[j] = self.points[j];
            x_sq += self.points[j].norm_squared();
            self.point_block(camera, j, robust, false, &mut block);
            if block.used == 0 {
                continue;
            }
            let mut d = Vector3::zeros();
            let mut v = block.v;
            for i in 0..3 {
                d[i] = tr.damping(v[(i, i)]);
                v[(i, i)] += d[i];
            }
            let Some(ch) = v.cholesky() else {
                *points_skipped += 1;
                continue;
            };
            let mut b = -block.g;
            for a in 0..block.n {
                b -= block.w[a].transpose() * self.step[usize::from(block.col[a])];
            }
            let dp = ch.solve(&b);
            model += (-block.g.dot(&dp) + dp.component_mul(&d).dot(&dp)) * half;
            step_sq += dp.norm_squared();
            self.points[j] += dp;
        }
        let mut c = 0;
        self.pose_backup.clear();
        for k in 0..self.keyframes.len() {
            // Same capacity as `keyframes`: cannot fail.
            let _ = self.pose_backup.push(self.keyframes[k].cam_from_world);
            x_sq += self.keyframes[k].cam_from_world.trans.norm_squared();
            if self.keyframes[k].fixed || c >= nf {
                continue;
            }
            let dc = self.step[c];
            model += (-self.grad[c].dot(&dc) + dc.component_mul(&self.damp[c]).dot(&dc)) * half;
            step_sq += dc.norm_squared();
            self.keyframes[k].cam_from_world = Se3::exp(&dc) * self.keyframes[k].cam_from_world;
            c += 1;
        }
        (model, step_sq, x_sq)
    }

    /// Puts back the values saved by [`Self::apply_step`].
    fn restore(&mut self) {
        for j in 0..self.points.len() {
            self.points[j] = self.point_backup[j];
        }
        for (k, b) in self.keyframes.iter_mut().zip(self.pose_backup.iter()) {
            k.cam_from_world = *b;
        }
    }
}

/// `(V + D)⁻¹` of a point block, or `None` if not positive definite.
fn damped_inverse<T: Real>(v: &Matrix3<T>, tr: &TrustRegion<T>) -> Option<Matrix3<T>> {
    let mut a = *v;
    for i in 0..3 {
        a[(i, i)] += tr.damping(v[(i, i)]);
    }
    a.cholesky().map(|c| c.inverse())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use std::boxed::Box;
    use std::vec::Vec;

    type Ba = WindowBa<f64, 8, 400, 3200>;

    fn cam() -> StereoCamera<f64> {
        StereoCamera::new(718.856, 718.856, 607.1928, 185.2157, 0.537_165).unwrap()
    }

    /// A forward-moving stereo rig (1 m per keyframe), points 4–40 m ahead.
    struct Sim {
        poses: Vec<Se3<f64>>,
        points: Vec<Vector3<f64>>,
        /// (kf, point, measurement, level, is_gross_outlier)
        obs: Vec<(u16, u32, Measurement<f64>, u8, bool)>,
    }

    /// `outlier_frac` of the points are on a "moving object": every observation of them after
    /// keyframe 0 is shifted by a consistent `shift_px` (a bias a kernel cannot average out).
    fn simulate(
        n_kf: usize,
        n_pts: usize,
        sigma_px: f64,
        outlier_frac: f64,
        shift_px: f64,
        seed: u64,
    ) -> Sim {
        let c = cam();
        let mut rng = Rng::new(seed);
        let poses: Vec<Se3<f64>> = (0..n_kf)
            .map(|k| {
                let xi = Vector6::new(0.02 * k as f64, 0.0, -(k as f64), 0.0, 0.01 * k as f64, 0.0);
                Se3::exp(&xi)
            })
            .collect();
        let points: Vec<Vector3<f64>> = (0..n_pts)
            .map(|_| {
                Vector3::new(
                    rng.uniform(-12.0, 12.0),
                    rng.uniform(-3.0, 2.0),
                    rng.uniform(4.0 + n_kf as f64, 40.0),
                )
            })
            .collect();
        let mut obs = Vec::new();
        for (j, p) in points.iter().enumerate() {
            let gross = (j as f64) < outlier_frac * n_pts as f64;
            for (k, t) in poses.iter().enumerate() {
                let Some(z) = c.project_stereo(&t.act(p)) else {
                    continue;
                };
                if !(z.x > 0.0 && z.x < 1226.0 && z.y > 0.0 && z.y < 370.0) {
                    continue;
                }
                let level = rng.below(4) as u8;
                let s = sigma_px * 1.2f64.powi(i32::from(level));
                let mut m = z + Vector3::new(rng.normal(), rng.normal(), rng.normal()) * s;
                let bad = gross && k > 0;
                if bad {
                    m += Vector3::new(shift_px, 0.3 * shift_px, shift_px);
                }
                let meas = if j % 7 == 3 {
                    Measurement::Mono { u: m.x, v: m.y }
                } else {
                    Measurement::Stereo {
                        u_l: m.x,
                        v: m.y,
                        u_r: m.z,
                    }
                };
                obs.push((k as u16, j as u32, meas, level, bad));
            }
        }
        Sim { poses, points, obs }
    }

    /// Loads the simulation perturbed (poses 1.. by ~10 cm / 0.5°, points by ~20 cm), with
    /// keyframe 0 fixed; `quality` gives each observation's q.
    fn load(sim: &Sim, quality: impl Fn(bool) -> f64, seed: u64) -> Box<Ba> {
        let mut rng = Rng::new(seed);
        let mut ba: Box<Ba> = Box::default();
        for (k, t) in sim.poses.iter().enumerate() {
            let d = Vector6::from_fn(|i, _| rng.normal() * if i < 3 { 0.1 } else { 0.01 });
            let init = if k == 0 { *t } else { Se3::exp(&d) * *t };
            ba.add_keyframe(init, k == 0).unwrap();
        }
        for p in &sim.points {
            let d = Vector3::from_fn(|_, _| rng.normal() * 0.2);
            ba.add_point(p + d).unwrap();
        }
        for &(k, j, m, level, bad) in &sim.obs {
            ba.add_observation(WindowObservation::new(k, j, m, level, quality(bad)))
                .unwrap();
        }
        ba
    }

    fn pose_rms(ba: &Ba, sim: &Sim) -> f64 {
        let e: f64 = ba
            .keyframes()
            .iter()
            .zip(&sim.poses)
            .map(|(k, t)| (k.cam_from_world.inverse().trans - t.inverse().trans).norm_squared())
            .sum();
        (e / sim.poses.len() as f64).sqrt()
    }

    #[test]
    fn reaches_the_noise_floor() {
        let sim = simulate(6, 300, 1.0, 0.0, 0.0, 3);
        let mut ba = load(&sim, |_| 1.0, 4);
        let stats = ba.solve(&cam(), &WindowConfig::converge(100)).unwrap();
        // The cost at the true values: the optimum must be at or below it, and not far below
        // (E[½Σe²] at the truth is ½·dof; the fit removes about ½·params of it).
        let mut truth = load(&sim, |_| 1.0, 4);
        for (k, t) in truth.keyframes.iter_mut().zip(&sim.poses) {
            k.cam_from_world = *t;
        }
        for (p, q) in truth.points.iter_mut().zip(&sim.points) {
            *p = *q;
        }
        let at_truth = truth.cost(&cam(), true).unwrap();
        let dof: f64 = sim.obs.iter().map(|o| f64::from(o.2.dof())).sum();
        let params = 6.0 * 5.0 + 3.0 * 300.0;
        assert!(
            stats.final_cost <= at_truth,
            "{} > {at_truth}",
            stats.final_cost
        );
        let expected = 0.5 * (dof - params);
        assert!(
            (stats.final_cost - expected).abs() < 0.1 * expected,
            "final {} vs expected {expected} (truth {at_truth})",
            stats.final_cost
        );
        assert_ne!(stats.termination, Termination::Budget);
        assert!(
            pose_rms(&ba, &sim) < 0.02,
            "pose rms {}",
            pose_rms(&ba, &sim)
        );
        // Fixed keyframe untouched.
        assert_eq!(ba.keyframes()[0].cam_from_world, sim.poses[0]);
        // Default ORB-SLAM2 schedule gets there too, and flags few inliers as outliers.
        let mut orb = load(&sim, |_| 1.0, 4);
        let s2 = orb.solve(&cam(), &WindowConfig::default()).unwrap();
        assert_eq!(s2.iterations, ROBUST_ITERATIONS + FINAL_ITERATIONS);
        assert!(
            pose_rms(&orb, &sim) < 0.02,
            "pose rms {}",
            pose_rms(&orb, &sim)
        );
        assert!(
            (s2.outliers as usize) < sim.obs.len() / 15,
            "{} outliers",
            s2.outliers
        );
    }

    #[test]
    fn older_keyframes_held_fixed() {
        // Keyframes 0 and 1 are outside the window (fixed at their true poses); 2..6 free.
        let sim = simulate(6, 250, 1.0, 0.0, 0.0, 31);
        let mut ba = load(&sim, |_| 1.0, 32);
        ba.keyframes[1] = Keyframe {
            cam_from_world: sim.poses[1],
            fixed: true,
        };
        let stats = ba.solve(&cam(), &WindowConfig::default()).unwrap();
        assert_eq!(stats.free_keyframes, 4);
        assert_eq!(ba.keyframes()[0].cam_from_world, sim.poses[0]);
        assert_eq!(ba.keyframes()[1].cam_from_world, sim.poses[1]);
        assert!(
            pose_rms(&ba, &sim) < 0.02,
            "pose rms {}",
            pose_rms(&ba, &sim)
        );
    }

    #[test]
    fn per_observation_delta_beats_uniform_delta_on_gross_outliers() {
        // 20 % of the points sit on a "moving object" (consistent 8 px bias after keyframe 0).
        let sim = simulate(6, 300, 1.0, 0.2, 8.0, 9);
        // The noise floor: the same problem without the biased observations' bias.
        let clean_sim = simulate(6, 300, 1.0, 0.0, 0.0, 9);
        let mut clean = load(&clean_sim, |_| 1.0, 10);
        clean.solve(&cam(), &WindowConfig::converge(100)).unwrap();
        let floor = pose_rms(&clean, &clean_sim);
        for config in [WindowConfig::converge(100), WindowConfig::default()] {
            let mut uniform = load(&sim, |_| 1.0, 10);
            uniform.solve(&cam(), &config).unwrap();
            // The costmap says those regions are unreliable: q = 0.05 there.
            let mut informed = load(&sim, |bad| if bad { 0.05 } else { 1.0 }, 10);
            informed.solve(&cam(), &config).unwrap();
            let (eu, ei) = (pose_rms(&uniform, &sim), pose_rms(&informed, &sim));
            assert!(
                ei < 0.8 * eu,
                "per-observation δ {ei} vs uniform {eu} ({config:?})"
            );
            assert!(
                ei < 1.1 * floor,
                "per-observation δ {ei} vs noise floor {floor}"
            );
        }
    }

    #[test]
    fn f32_solves_like_f64() {
        let sim = simulate(5, 200, 1.0, 0.0, 0.0, 21);
        let mut b64 = load(&sim, |_| 1.0, 22);
        let s64 = b64.solve(&cam(), &WindowConfig::default()).unwrap();
        let mut b32: Box<WindowBa<f32, 8, 400, 3200>> = Box::default();
        for k in b64
            .keyframes
            .iter()
            .zip(load(&sim, |_| 1.0, 22).keyframes.iter())
        {
            b32.add_keyframe(k.1.cam_from_world.cast(), k.1.fixed)
                .unwrap();
        }
        for p in load(&sim, |_| 1.0, 22).points.iter() {
            b32.add_point(p.cast()).unwrap();
        }
        for o in b64.observations() {
            b32.add_observation(WindowObservation {
                keyframe: o.keyframe,
                point: o.point,
                measurement: o.measurement.cast(),
                inv_sigma2: o.inv_sigma2 as f32,
                huber_delta: o.huber_delta as f32,
            })
            .unwrap();
        }
        let s32 = b32.solve(&cam().cast(), &WindowConfig::default()).unwrap();
        assert!((s32.final_cost - s64.final_cost).abs() < 1e-3 * s64.final_cost);
        for (a, b) in b32.keyframes().iter().zip(b64.keyframes()) {
            let d = a.cam_from_world.cast::<f64>().trans - b.cam_from_world.trans;
            assert!(d.norm() < 1e-3, "{d:?}");
        }
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]
        /// Arbitrary (finite) garbage: wild poses, points on or behind the camera plane, huge
        /// measurements, zero weights. Solve returns Ok or Err and the values stay finite.
        #[test]
        fn random_problems_never_panic(
            seed in 0u64..1_000_000,
            n_kf in 1usize..4,
            n_pts in 1usize..6,
            scale in proptest::sample::select(std::vec![1e-3f32, 1.0, 1e3, 1e8]),
        ) {
            let mut rng = Rng::new(seed);
            let mut u = |s: f32| (rng.uniform(-1.0, 1.0) as f32) * s;
            let mut ba: Box<WindowBa<f32, 4, 6, 24>> = Box::default();
            let c = cam().cast::<f32>();
            for k in 0..n_kf {
                let xi = Vector6::new(u(scale), u(scale), u(scale), u(4.0), u(4.0), u(4.0));
                ba.add_keyframe(Se3::exp(&xi), k == 0 && u(1.0) > 0.0).unwrap();
            }
            for _ in 0..n_pts {
                ba.add_point(Vector3::new(u(scale), u(scale), u(scale))).unwrap();
            }
            for k in 0..n_kf {
                for j in 0..n_pts {
                    let m = if u(1.0) > 0.0 {
                        Measurement::Stereo { u_l: u(scale * 1e3), v: u(scale * 1e3), u_r: u(scale * 1e3) }
                    } else {
                        Measurement::Mono { u: u(1e3), v: u(1e3) }
                    };
                    let mut o = WindowObservation::new(k as u16, j as u32, m, (j % 8) as u8, u(1.0).abs());
                    if u(1.0) > 0.8 {
                        o.inv_sigma2 = 0.0;
                    }
                    ba.add_observation(o).unwrap();
                }
            }
            let cfg = if u(1.0) > 0.0 { WindowConfig::default() } else { WindowConfig::converge(20) };
            if let Ok(stats) = ba.solve(&c, &cfg) {
                proptest::prop_assert!(stats.iterations <= 20);
                for k in ba.keyframes() {
                    proptest::prop_assert!(k.cam_from_world.is_finite());
                }
                for p in ba.points() {
                    proptest::prop_assert!(p.iter().all(|x| x.is_finite()));
                }
            }
        }
    }

    /// A firmware can hold the preset's solver in a `static`.
    static STATIC_BA: crate::preset::qvga::WindowBa = crate::preset::qvga::WindowBa::new_const();

    #[test]
    fn const_constructor_is_empty() {
        assert!(STATIC_BA.keyframes().is_empty() && STATIC_BA.observations().is_empty());
        let a: Box<WindowBa<f64, 3, 5, 7>> = Box::new(WindowBa::<f64, 3, 5, 7>::new_const());
        let b: Box<WindowBa<f64, 3, 5, 7>> = Box::default();
        assert_eq!(a.s, b.s);
        assert_eq!(a.point_backup, b.point_backup);
    }

    #[test]
    fn degenerate_inputs_never_panic() {
        let c = cam();
        let cfg = WindowConfig::default();
        let mut ba: Box<WindowBa<f32, 4, 8, 16>> = Box::default();
        // No observations.
        assert_eq!(
            ba.solve(&c.cast(), &cfg).unwrap_err(),
            BaError::NoObservations
        );
        // Bad inputs are refused at the boundary.
        assert!(ba
            .add_keyframe(Se3::exp(&Vector6::from_element(f32::NAN)), false)
            .is_err());
        assert!(ba.add_point(Vector3::new(0.0, f32::NAN, 1.0)).is_err());
        let k = ba.add_keyframe(Se3::identity(), false).unwrap();
        let p = ba.add_point(Vector3::new(0.0, 0.0, -5.0)).unwrap();
        let m = Measurement::Stereo {
            u_l: 600.0f32,
            v: 180.0,
            u_r: 590.0,
        };
        assert_eq!(
            ba.add_observation(WindowObservation::new(k, 7, m, 0, 1.0))
                .unwrap_err(),
            BaError::IndexOutOfRange { index: 0 }
        );
        let nan = Measurement::Mono {
            u: f32::NAN,
            v: 1.0,
        };
        assert!(matches!(
            ba.add_observation(WindowObservation::new(k, p, nan, 0, 1.0)),
            Err(BaError::NotFinite { .. })
        ));
        let mut neg = WindowObservation::new(k, p, m, 0, 1.0);
        neg.inv_sigma2 = -1.0;
        assert!(matches!(
            ba.add_observation(neg),
            Err(BaError::InvalidWeight { .. })
        ));
        // Only a point behind the camera.
        ba.add_observation(WindowObservation::new(k, p, m, 0, 1.0))
            .unwrap();
        assert_eq!(
            ba.solve(&c.cast(), &cfg).unwrap_err(),
            BaError::NoObservations
        );
        assert_eq!(ba.outliers(), &[true]);
        // Capacity: a second observation of the same point by the same keyframe is fine, but
        // more than KF observations of one point are refused; the table itself is bounded.
        for _ in 0..4 {
            ba.add_observation(WindowObservation::new(k, p, m, 0, 1.0))
                .unwrap();
        }
        assert_eq!(
            ba.solve(&c.cast(), &cfg).unwrap_err(),
            BaError::TooManyObservationsOfPoint { point: 0 }
        );
        ba.clear();
        // All outliers with q = 0 (zero weight) and everything fixed: a no-op, not a panic.
        let k0 = ba.add_keyframe(Se3::identity(), true).unwrap();
        let k1 = ba.add_keyframe(Se3::identity(), false).unwrap();
        let q = ba.add_point(Vector3::new(0.5, 0.2, 10.0)).unwrap();
        for kf in [k0, k1] {
            ba.add_observation(WindowObservation::new(kf, q, m, 0, 0.0))
                .unwrap();
        }
        let before = (ba.keyframes()[1], ba.points()[0]);
        let s = ba.solve(&c.cast(), &cfg).unwrap();
        assert_eq!((ba.keyframes()[1], ba.points()[0]), before);
        assert_eq!(s.outliers, 2);
        assert!(s.final_cost.is_finite());
        // Capacity of the observation table.
        for i in 0..16 {
            let r = ba.add_observation(WindowObservation::new(k0, q, m, 0, 1.0));
            assert_eq!(r.is_ok(), i < 14, "{i}");
        }
    }
}
