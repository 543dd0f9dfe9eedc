//! # ivslam-core
//!
//! The part of ivslam that runs on the robot: `#![no_std]`, no heap, no I/O, no clock, no
//! threads. Every buffer has a capacity fixed by a [`preset`]; large regions (image planes,
//! pyramids, the CNN arena) live in structs the integrator places (a `static` on an MCU, a `Box`
//! on a host). The same input gives the same bits on x86-64, AArch64 and the Cortex-M7.
//!
//! ## The layers, bottom up
//!
//! 1. [`math`]: the only place float functions are called (libm), and the [`math::Real`] trait
//!    that lets geometry run in `f32` or `f64`.
//! 2. [`digest`]: FNV-1a over canonical bit patterns; golden and cross-architecture tests compare
//!    these.
//! 3. [`rng`]: the seeded PRNG that is the core's only randomness.
//! 4. [`image`]: checked borrowed views and fixed-capacity planes; [`pgm`]: a checked PGM
//!    reader; [`pyramid`]: the 8-level,
//!    factor-1.2 image pyramid (ORB-SLAM2 conventions) in one fixed buffer.
//! 5. [`geometry`]: SO(3)/SE(3) with exp/log and frame-typed names (`world_from_cam`);
//!    [`camera`]: the rectified stereo pinhole with analytic Jacobians.
//! 6. [`preset`]: every capacity of the system, per target (`Qvga`, `Vga`, `Kitti`), with the
//!    compile-time check that `Qvga` fits 1 MiB.
//! 7. [`workload`]: reference computations reduced to digests, run identically by the firmware,
//!    the AArch64 probe and the x86 tests.
//!
//! ## The frame pipeline
//!
//! 8. [`cnn`]: the introspection function's int8 runtime: a checked model blob, reference and
//!    fast kernels, an arena planned at load; it writes the costmap grid ([`costmap`]).
//! 9. [`orb`]: ORB extraction (FAST-9 on a grid, per-level and per-cell budgets, optional costmap
//!    guidance, intensity-centroid orientation, steered BRIEF) into a fixed-capacity
//!    [`orb::Features`], with caller-owned [`orb::OrbScratch`].
//! 10. [`stereo`]: ORB-SLAM2's stereo matching on rectified pairs: `u_r` and depth per left
//!     keypoint. [`matcher`]: Hamming distance, best/second-best with the ratio test and the
//!     rotation-consistency histogram, shared with tracking.
//! 11. [`ba`]: bundle adjustment — pose-only optimisation for tracking and the sliding-window BA
//!     (Schur complement, fixed memory), both with IV-SLAM's per-observation Huber threshold.
//! 12. [`tracking`]: the frame step that ties them together: `Tracker::track(left, right, t_ns,
//!     costmap, workspace)` builds the pyramids, extracts ORB, matches stereo, tracks against
//!     the fixed-capacity map, decides keyframes, runs the window BA ([`ba`]) and reports the
//!     pose, status, counts and per-feature χ² (`preset::<p>::Tracker` / `TrackerWorkspace`
//!     are the sized types).

#![no_std]
#![forbid(unsafe_code)]
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]
#![warn(missing_docs)]
// `!(x > 0.0)` is how the core rejects NaN together with out-of-range values; keep it.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

#[cfg(test)]
extern crate std;

/// Whether the target has the vector units the lane-wise kernels (ORB, pyramid, stereo) are
/// written for: x86-64 and AArch64. Elsewhere (Cortex-M) the per-pixel reference kernels run:
/// the same results, without the lanes' wasted scalar work.
pub(crate) const VECTOR_UNITS: bool = cfg!(any(target_arch = "x86_64", target_arch = "aarch64"));

pub mod ba;
pub mod camera;
pub mod cnn;
pub mod costmap;
pub mod digest;
pub mod geometry;
pub mod image;
pub mod matcher;
pub mod math;
pub mod orb;
pub mod pgm;
pub mod preset;
pub mod pyramid;
pub mod rng;
pub mod stereo;
pub mod tracking;
pub mod workload;
