//! The `ivslam` subcommands, one module each.

pub mod audit;
pub mod eval;
pub mod synth;
