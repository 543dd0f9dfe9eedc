//! # ivslam-host
//!
//! The std side of ivslam: everything that runs on a workstation around the no_std core —
//! dataset readers and writers, the synthetic world, replay, label generation, training, model
//! export, evaluation, plots and the memory audit. The `ivslam` binary is a thin CLI over this
//! library; each subcommand lives in [`cmd`].
//!
//! - [`dataset`]: rectified stereo sequences (KITTI, EuRoC with undistortion + rectification)
//!   and trajectories (TUM, KITTI, EuRoC CSV).
//! - [`eval`]: RPE / APE exactly as evo, failure segments, MDBF.

pub mod ba;
pub mod cmd;
pub mod dataset;
pub mod eval;
pub mod frontend;
pub mod model;
pub mod replay;
pub mod stack;
pub mod synth;
