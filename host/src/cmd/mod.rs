//! The `ivslam` subcommands, one module each.

pub mod audit;
pub mod ba;
pub mod orb;
pub mod stereo;
pub mod eval;
pub mod synth;
pub mod costmap;
pub mod export;
pub mod reference_model;
