//! Running jobs: the scheduler (a queue with a configurable number of concurrent jobs) and
//! what each job kind does.

pub mod grounding_job;
pub mod kinds;
pub mod progress;
pub mod pvn2_job;
pub mod ray_executor;
pub mod scheduler;

pub use scheduler::{Hub, Scheduler};
