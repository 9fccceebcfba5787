//! Types shared by every aviary crate and by its HTTP API and log files.
//!
//! # Units and frames (stated once, used everywhere)
//!
//! * All quantities are SI: metres, seconds, radians, kilograms, newtons. Angular rates are
//!   rad/s, rotor speeds rad/s. Only user-facing text (such as instruction phrases) uses other
//!   words.
//! * **World frame: ENU.** `x` points east, `y` north, `z` up; the ground is the plane `z = 0`.
//!   Positions without further qualification are world positions.
//! * **Body frame: FLU.** `x` points forward (out of the camera), `y` to the left, `z` up
//!   through the rotor disc.
//! * **Heading frame.** The body frame with roll and pitch removed: `x` is the horizontal
//!   forward direction, `z` is world up. Pose increments and velocity commands live here.
//! * **Attitude** is yaw-pitch-roll, intrinsic Z-Y'-X'' (`R = Rz(yaw) * Ry(pitch) * Rx(roll)`),
//!   mapping body vectors to world vectors. Yaw 0 faces east, positive yaw turns left
//!   (counter-clockwise seen from above); positive pitch lowers the nose; positive roll lowers
//!   the right side.
//!
//! The serialised forms (field names, enum spellings) are part of aviary's contracts with
//! outside tools: add fields freely, never rename.

pub mod action;
pub mod episode;
pub mod error;
pub mod events;
pub mod flights;
pub mod jobs;
pub mod metrics;
pub mod objects;
pub mod pose;
pub mod world;

pub use action::{Action, PoseIncrement, VelocityCommand};
pub use episode::{
    EpisodeRecord, EpisodeSpec, EpisodeSummary, Outcome, PolicySpec, TrajectorySample,
};
pub use error::FieldError;
pub use pose::{Point2, Point3, Pose};
pub use world::{OrchardScenario, WorldKind, WorldSpec};
