//! Why a job did not succeed, as every job kind reports it.

use aviary_learners::LearnError;
use aviary_proto::FieldError;

/// Why a job did not succeed.
#[derive(Debug, thiserror::Error)]
pub enum JobError {
    /// Stopped on request (or by shutdown) after checkpointing.
    #[error("cancelled")]
    Cancelled,
    /// The spec is invalid (caught at submission; kept for specs stored by older builds).
    #[error(transparent)]
    Invalid(#[from] FieldError),
    /// It failed.
    #[error("{0}")]
    Failed(String),
}

impl From<LearnError> for JobError {
    fn from(e: LearnError) -> Self {
        match e {
            LearnError::Cancelled => JobError::Cancelled,
            LearnError::Invalid(f) => JobError::Invalid(f),
            other => JobError::Failed(other.to_string()),
        }
    }
}
