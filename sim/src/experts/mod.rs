//! Privileged experts: drif's carrot planner for instruction following and the DDP teacher
//! for the orchard.

pub mod carrot;
pub mod ddp;

pub use carrot::{CarrotParams, CarrotPlanner};
