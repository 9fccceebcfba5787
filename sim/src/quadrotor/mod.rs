//! The quadrotor: parameters, state and rigid-body dynamics.
//!
//! [`Quadrotor`] integrates the 6-DoF dynamics itself (a few hundred flops per step) so that
//! many worlds can be stepped at millions of steps per second; [`rapier_body`] flies the same
//! model as a rapier rigid body, which tests use to cross-check the two.

mod dynamics;
mod params;
pub mod rapier_body;

pub use dynamics::{Quadrotor, QuadrotorState, StepForces};
pub use params::{QuadrotorParams, RotorLayout};
