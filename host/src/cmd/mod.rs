//! The `ivslam` subcommands, one module each.

pub mod audit;
pub mod ba;
pub mod costmap;
pub mod demo;
pub mod eval;
pub mod export;
pub mod orb;
pub mod pack;
pub mod reference_model;
pub mod replay;
pub mod stereo;
pub mod synth;
