//! # ivslam-host
//!
//! The std side of ivslam: everything that runs on a workstation around the no_std core —
//! dataset readers and writers, the synthetic world, replay, label generation, training, model
//! export, evaluation, plots and the memory audit. The `ivslam` binary is a thin CLI over this
//! library; each subcommand lives in [`cmd`].

pub mod cmd;
pub mod model;
pub mod stack;
