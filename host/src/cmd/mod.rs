//! The `ivslam` subcommands, one module each.

pub mod audit;
pub mod costmap;
pub mod export;
pub mod reference_model;
