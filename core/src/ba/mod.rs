//! Bundle adjustment: pose-only optimisation (tracking) and the sliding-window BA (mapping),
//! with IV-SLAM's per-observation Huber threshold.
//!
//! ## The cost (DESIGN.md §6)
//!
//! An observation of a point `p_w` by a keyframe `cam_from_world` has the pixel residual
//! `r = π(cam_from_world · p_w) − z` ([`observation`]; stereo `(u_l, v, u_r)`, mono `(u, v)`),
//! information `Ω = I/σ²` with `σ = 1.2^level`, and squared Mahalanobis error `e² = rᵀΩr`.
//! Each observation carries its own Huber threshold `δ_k = sqrt(χ²₀.₉₅(dof)) · q_k`
//! ([`robust`]), `q_k = (1 − c_k)/(1 + c_k)` from the costmap (q = 1 without introspection).
//! The optimisers minimise `F = ½ Σ ρ_k(e²_k)` (Ceres' convention; g2o and ORB-SLAM2 print
//! `Σ ρ`, twice this).
//!
//! ## Robust weighting: IRLS
//!
//! The Gauss–Newton model uses the IRLS weight `w = ρ'(e²)` on `JᵀΩJ` and `JᵀΩr`
//! (`ρ' = 1` inside the threshold, `δ/e` outside). The Triggs second-order correction is not
//! applied: for Huber `ρ'' ≤ 0`, and Ceres' own corrector falls back to exactly this IRLS
//! scaling when `ρ'' ≤ 0`, so both solvers minimise the same model. `δ = 0` (q = 0) gives
//! `ρ = 0`, `w = 0`: the observation drops out, with no division.
//!
//! ## The solver
//!
//! Both optimisers are Levenberg–Marquardt on the left SE(3) perturbation `T ← exp(ξ)·T`,
//! `ξ = (ρ, ω)`, with Marquardt's diagonal damping `H + diag(H)/μ` (diagonal clamped to
//! [[`MIN_LM_DIAGONAL`], [`MAX_LM_DIAGONAL`]]) and Nielsen's trust-region update of `μ` — the
//! strategy of Ceres' `LEVENBERG_MARQUARDT`. An *iteration* is one damped solve, accepted or
//! not (Ceres' count). Budgets are fixed counts; the optional tolerances stop earlier, which is
//! still deterministic.
//!
//! - [`pose`]: ORB-SLAM2's `PoseOptimization`: 4 rounds × 10 iterations restarting from the
//!   initial pose, χ² gates re-evaluated each round, kernel dropped in the last round.
//! - [`window`]: the sliding-window BA, landmarks eliminated by the Schur complement into a
//!   dense block system over the free keyframes, 5 robust iterations, outlier removal, 10 more
//!   without the kernel. All storage is inline in [`window::WindowBa`] (no heap).
//!
//! ## Precision
//!
//! Everything is generic over [`crate::math::Real`]. Measured on the shipped 10-keyframe,
//! 1000-point KITTI-like problem (BENCHMARKS.md, "Bundle adjustment vs Ceres"), f32 against f64:
//! window BA to convergence, final cost 4.7e-7 relative apart, poses ≤ 2.2e-6 m / 4.7e-6°;
//! ORB-SLAM2's 5 + 10 schedule, cost 8e-7 apart, same accuracy; pose-only on every keyframe,
//! poses ≤ 1.1e-6 m apart and no inlier flag differs. Both stages therefore run in **f32** on
//! the boards (`preset::*::WindowBa`; the Cortex-M7's FPU is single precision, f64 is
//! soft-float there). The host's `ivslam ba` uses f64: matching Ceres to 1e-6 needs it, and f32
//! cannot meet a 1e-8 function tolerance (its cost evaluation is noisier than that).
//!
//! ## Example (tracking)
//!
//! ```
//! use ivslam_core::ba::{optimize_pose, Measurement, PoseConfig, PoseObservation};
//! use ivslam_core::camera::StereoCamera;
//! use ivslam_core::geometry::Se3;
//! use nalgebra::Vector3;
//!
//! let cam = StereoCamera::new(458.0f32, 458.0, 160.0, 120.0, 0.11).unwrap();
//! let truth = Se3::<f32>::identity();
//! let obs: Vec<PoseObservation<f32>> = (0..30)
//!     .map(|i| {
//!         let p = Vector3::new((i % 6) as f32 - 2.5, (i / 6) as f32 - 2.0, 4.0 + (i % 4) as f32);
//!         let z = cam.project_stereo(&truth.act(&p)).unwrap();
//!         let m = Measurement::Stereo { u_l: z.x, v: z.y, u_r: z.z };
//!         PoseObservation::new(p, m, 0, 1.0) // level 0, costmap quality q = 1
//!     })
//!     .collect();
//! let (mut chi2, mut inlier) = ([0.0f32; 30], [false; 30]);
//! let start = Se3::exp(&nalgebra::Vector6::new(0.05, 0.0, -0.1, 0.0, 0.01, 0.0));
//! let r = optimize_pose(&cam, &start, &obs, &PoseConfig::default(), &mut chi2, &mut inlier)
//!     .unwrap();
//! assert_eq!(r.inliers, 30);
//! assert!(r.cam_from_world.trans.norm() < 1e-3);
//! ```

pub mod observation;
pub mod pose;
pub mod robust;
pub mod window;

pub use observation::{Linearization, Measurement};
pub use pose::{optimize_pose, PoseConfig, PoseObservation, PoseResult, PoseStats};
pub use robust::{huber, huber_delta, Huber, CHI2_MONO_95, CHI2_STEREO_95};
pub use window::{Keyframe, WindowBa, WindowConfig, WindowObservation, WindowStats};

/// Smallest value of the LM damping diagonal (Ceres' `min_lm_diagonal`).
pub const MIN_LM_DIAGONAL: f64 = 1e-6;
/// Largest value of the LM damping diagonal (Ceres' `max_lm_diagonal`).
pub const MAX_LM_DIAGONAL: f64 = 1e32;
/// Smallest step-quality ratio that accepts a step (Ceres' `min_relative_decrease`).
pub const MIN_RELATIVE_DECREASE: f64 = 1e-3;
/// Initial trust-region radius μ (Ceres' `initial_trust_region_radius`).
pub const INITIAL_TRUST_RADIUS: f64 = 1e4;
/// Largest trust-region radius (Ceres' `max_trust_region_radius`).
pub const MAX_TRUST_RADIUS: f64 = 1e16;
/// Below this radius the solver gives up (Ceres' `min_trust_region_radius`).
pub const MIN_TRUST_RADIUS: f64 = 1e-32;

/// Why bundle adjustment could not run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BaError {
    /// No observation could be used (empty input, or every one behind its camera).
    NoObservations,
    /// Fewer usable observations than the optimiser needs.
    TooFewObservations {
        /// Usable observations.
        usable: u32,
        /// Needed.
        needed: u32,
    },
    /// An input value is NaN or infinite (observation / point / pose index given).
    NotFinite {
        /// What was not finite.
        what: &'static str,
        /// Its index.
        index: u32,
    },
    /// An information weight or Huber threshold is negative.
    InvalidWeight {
        /// Observation index.
        index: u32,
    },
    /// An observation names a keyframe or point that does not exist.
    IndexOutOfRange {
        /// Observation index.
        index: u32,
    },
    /// A fixed-capacity table is full.
    CapacityExceeded {
        /// Which table.
        what: &'static str,
        /// Its capacity.
        capacity: u32,
    },
    /// An output slice is shorter than the observation list.
    OutputTooShort,
    /// A point has more observations than there are keyframe slots (duplicate observations).
    TooManyObservationsOfPoint {
        /// Point index.
        point: u32,
    },
    /// The configuration is unusable (zero rounds, negative tolerance, ...).
    InvalidConfig,
}

impl core::fmt::Display for BaError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::NoObservations => write!(f, "no usable observation"),
            Self::TooFewObservations { usable, needed } => {
                write!(f, "{usable} usable observations, {needed} needed")
            }
            Self::NotFinite { what, index } => write!(f, "{what} {index} is not finite"),
            Self::InvalidWeight { index } => {
                write!(
                    f,
                    "observation {index} has a negative information or Huber threshold"
                )
            }
            Self::IndexOutOfRange { index } => {
                write!(f, "observation {index} names a missing keyframe or point")
            }
            Self::CapacityExceeded { what, capacity } => {
                write!(f, "{what} table full (capacity {capacity})")
            }
            Self::OutputTooShort => write!(f, "output slice shorter than the observations"),
            Self::TooManyObservationsOfPoint { point } => {
                write!(f, "point {point} has more observations than keyframe slots")
            }
            Self::InvalidConfig => write!(f, "invalid bundle-adjustment configuration"),
        }
    }
}

impl core::error::Error for BaError {}

/// Why an LM run stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Termination {
    /// The iteration budget was spent.
    #[default]
    Budget,
    /// Relative cost decrease below the function tolerance.
    FunctionTolerance,
    /// Largest gradient entry below the gradient tolerance.
    GradientTolerance,
    /// Step below the parameter tolerance.
    ParameterTolerance,
    /// The trust region collapsed (no step decreases the cost).
    TrustRegionCollapsed,
}

/// Trust-region state shared by both optimisers (Ceres' LM strategy).
#[derive(Clone, Copy, Debug)]
pub(crate) struct TrustRegion<T> {
    pub radius: T,
    decrease_factor: T,
}

impl<T: crate::math::Real> TrustRegion<T> {
    pub fn new(radius: T) -> Self {
        Self {
            radius,
            decrease_factor: T::lit(2.0),
        }
    }

    /// The damping `clamp(h_ii)/μ` for a Hessian diagonal entry.
    #[inline]
    pub fn damping(&self, h_ii: T) -> T {
        crate::math::clamp(h_ii, T::lit(MIN_LM_DIAGONAL), T::lit(MAX_LM_DIAGONAL)) / self.radius
    }

    /// After an accepted step of quality `rho`.
    pub fn accept(&mut self, rho: T) {
        let t = T::lit(2.0) * rho - T::one();
        let shrink = T::one() - t * t * t;
        let f = if shrink > T::lit(1.0 / 3.0) {
            shrink
        } else {
            T::lit(1.0 / 3.0)
        };
        self.radius /= f;
        if self.radius > T::lit(MAX_TRUST_RADIUS) {
            self.radius = T::lit(MAX_TRUST_RADIUS);
        }
        self.decrease_factor = T::lit(2.0);
    }

    /// After a rejected step; `false` when the radius has collapsed.
    pub fn reject(&mut self) -> bool {
        self.radius /= self.decrease_factor;
        self.decrease_factor *= T::lit(2.0);
        self.radius >= T::lit(MIN_TRUST_RADIUS)
    }
}
