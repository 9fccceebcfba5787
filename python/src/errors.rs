//! Rust errors as Python exceptions: a bad setting, seed or action is a `ValueError` naming
//! the field; a failure of the simulator or renderer is a `RuntimeError`.

use pyo3::PyErr;
use pyo3::exceptions::{PyRuntimeError, PyValueError};

use aviary_sim::vector_env::VectorEnvError;

/// The exception for a vector-environment error.
pub fn vector_env(e: VectorEnvError) -> PyErr {
    match e {
        VectorEnvError::Invalid(f) => PyValueError::new_err(f.to_string()),
        other => PyRuntimeError::new_err(other.to_string()),
    }
}
