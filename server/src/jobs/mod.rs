//! Running jobs: the scheduler (a queue with a configurable number of concurrent jobs), the
//! job-kind interface (`job_kind.rs`) and the registry of kinds, one file each (`kinds/`).

pub mod episode_logging;
pub mod hub;
pub mod job_error;
pub mod job_kind;
pub mod kinds;
pub mod progress;
pub mod ray_cluster;
pub mod ray_executor;
pub mod scheduler;

pub use hub::Hub;
pub use scheduler::Scheduler;
