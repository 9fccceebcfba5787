//! aviary's learners: models (ResNet8 waypoint classifier, U-Net segmenter), their losses and
//! checkpoints, and training-throughput benchmarks. Model code is backend-agnostic: tensors
//! live on a runtime-chosen [`burn::tensor::Device`] ([`device`]).

pub mod allocator;
pub mod arena_specs;
pub mod bench;
pub mod bins;
pub mod checkpoint;
pub mod device;
pub mod flight_watch;
pub mod ground_map;
pub mod grounding;
pub mod kernels;
pub mod layers;
pub mod lingunet;
pub mod losses;
pub mod ops;
pub mod orchard;
pub mod pipeline;
pub mod pvn;
pub mod resnet8;
pub mod rl;
pub mod runs;
pub mod runtime;
pub mod schemas;
pub mod seeded_init;
pub mod segmenter;
pub mod sureal;
pub mod tensors;
pub mod text;
pub mod unet;

/// Errors of the learners.
#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    /// A device could not be selected.
    #[error("device: {0}")]
    Device(String),
    /// A checkpoint is missing, corrupt or of another model.
    #[error("checkpoint {path}: {problem}")]
    Checkpoint {
        /// The file or directory.
        path: String,
        /// What is wrong.
        problem: String,
    },
    /// A dataset file is missing, corrupt or of another format.
    #[error("dataset {path}: {problem}")]
    Data {
        /// The file or directory.
        path: String,
        /// What is wrong.
        problem: String,
    },
    /// The run was cancelled (by its `Progress`); checkpoints written so far stay.
    #[error("cancelled")]
    Cancelled,
    /// The simulator or renderer failed.
    #[error("simulator: {0}")]
    Sim(String),
    /// Invalid input data or configuration.
    #[error(transparent)]
    Invalid(#[from] aviary_proto::FieldError),
    /// A runtime channel or journal failed.
    #[error("runtime: {0}")]
    Runtime(#[from] runtime::RuntimeError),
}
