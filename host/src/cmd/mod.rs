//! The `ivslam` subcommands, one module each.

pub mod audit;
pub mod ba;
pub mod demo;
pub mod eval;
pub mod orb;
pub mod replay;
pub mod stereo;
pub mod synth;
