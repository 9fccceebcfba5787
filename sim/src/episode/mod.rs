//! Episodes: `reset(seed)` builds the world and task, `step(command)` flies one action period
//! of fixed-step physics. The same spec gives the same episode bit for bit, however fast the
//! wall clock runs.
//!
//! [`Episode`] serves both task families; [`Task`] holds what differs (an instruction and its
//! ground-truth path, or an orchard and its fruit). [`runner`] runs whole episodes with a
//! policy, one or many in parallel.

mod core;
mod policy;
pub mod runner;
mod task;
pub mod vision;

pub use core::{Command, Episode, Observation, StepResult};
pub use policy::{ExpertPolicy, HoverPolicy, Policy, make_policy};
pub use task::{ArenaTask, OrchardTask, Task};
