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
pub mod instructions;
pub mod path;
pub mod collision;
pub mod experts;
pub mod metrics;
