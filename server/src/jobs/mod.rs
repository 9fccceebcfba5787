//! Running jobs: the scheduler (a queue with a configurable number of concurrent jobs) and
//! what each job kind does.

pub mod episode_logging;
pub mod grounding_job;
pub mod hub;
pub mod job_configs;
pub mod job_error;
pub mod kinds;
pub mod progress;
pub mod pvn2_job;
pub mod ray_cluster;
pub mod ray_executor;
pub mod scheduler;

pub use hub::Hub;
pub use scheduler::Scheduler;
