//! The orchard learner (thesis chapter 3, REFERENCE.md B): a U-Net segments the fruit, a
//! ResNet8 maps RGB + mask to three waypoints, both trained from the privileged searching
//! DDP teacher's demonstrations, then refined by asynchronous DAgger, and evaluated in closed
//! loop with the thesis's failsafes.

pub mod baseline;
pub mod config;
pub mod dagger;
pub mod dataset;
pub mod eval;
pub mod live_flight;
pub mod lr_schedule;
pub mod pipeline;
pub mod policy;
pub mod sample;
pub mod seeds;
pub mod student;
pub mod teacher_data;
pub mod tensors;

pub use config::OrchardTrainConfig;
pub use eval::EvalReport;
pub use pipeline::{TrainReport, train_orchard};
