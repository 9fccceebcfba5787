//! The simulator's error type.

use aviary_proto::FieldError;

/// Errors from building worlds, episodes and datasets.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A user-supplied parameter is invalid; names the field.
    #[error("invalid {0}")]
    Invalid(#[from] FieldError),
    /// Random generation failed to satisfy its constraints.
    #[error("could not generate {what} in {attempts} attempts (seed {seed})")]
    Generation {
        /// What was being generated.
        what: &'static str,
        /// How many attempts were made.
        attempts: usize,
        /// The seed that failed.
        seed: u64,
    },
    /// A file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The underlying error.
        source: std::io::Error,
    },
}
