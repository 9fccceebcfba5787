//! Running jobs: the scheduler (a queue with a configurable number of concurrent jobs) and
//! what each job kind does.

pub mod kinds;
pub mod scheduler;

pub use scheduler::{Hub, Scheduler};
