//! Cascaded flight control down to rotor speeds.
//!
//! ```text
//! VelocityController (drif: v, yaw rate at fixed height) ─┐
//! PositionTracker (PD on a Reference trajectory) ─────────┼─> AccelerationCommand
//!                                                          │
//! FlightController: acceleration -> thrust + attitude (geometric SO(3) control) -> Mixer
//!                                                          -> rotor speed commands
//! ```

mod attitude;
mod mixer;
mod position_tracker;
mod reference;
mod velocity_controller;

pub use attitude::{AccelerationCommand, AttitudeGains, FlightController};
pub use mixer::Mixer;
pub use position_tracker::{PositionTracker, TrackerGains};
pub use reference::{Reference, ReferenceKnot, ReferenceSample};
pub use velocity_controller::{VelocityController, VelocityGains};
