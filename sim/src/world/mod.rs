//! Worlds: static geometry held as rapier colliders (the single source of geometry for
//! physics, queries and rendering) plus per-object metadata.
//!
//! Every object is made of [`Primitive`]s. Solid parts end an episode when the drone touches
//! them; soft parts (leaves) hide things from the camera and from occlusion rays but can be
//! flown through.

pub mod arena;
mod geometry;
mod landmark_def;
pub mod landmarks;
pub mod novel_objects;
pub mod occlusion;
pub mod orchard;

pub use geometry::{ObjectClass, Part, Primitive, RayHit, World, WorldObject};
