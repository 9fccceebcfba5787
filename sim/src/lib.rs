//! aviary's simulator: quadrotor dynamics, flight control, worlds, instructions, experts,
//! episodes and metrics.
//!
//! Units and frames are those stated once in [`aviary_proto`]: SI units, world ENU, body FLU.

pub mod control;
pub mod error;
pub mod math;
pub mod quadrotor;
pub mod rng;
pub mod world;

pub use error::SimError;
pub mod bench;
pub mod collision;
pub mod episode;
pub mod experts;
pub mod instructions;
pub mod metrics;
pub mod object_database;
pub mod path;
pub mod render;
pub mod vector_env;
