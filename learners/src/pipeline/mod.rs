//! Staged, resumable training runs shared by every task (orchard, PVN2): a run lives in one
//! output directory ([`RunDir`]) holding its configuration, one checkpoint directory per named
//! stage, and the final report. A stage that finished is loaded instead of rerun; a stage that
//! trains in steps keeps its newest step checkpoints ([`StepCheckpoints`]) so a killed run
//! resumes where it stopped. Progress, metrics and cancellation go through [`Progress`], which
//! the CLI draws as bars and the server streams as job events.

mod job_events;
mod progress;
mod run_dir;
mod steps;

pub use job_events::{JobEvents, PROGRESS_EVERY_S, unix_now};
pub use progress::{Progress, Silent, check_cancelled};
pub use run_dir::{RunDir, write_atomic};
pub use steps::StepCheckpoints;
