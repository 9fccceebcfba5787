//! `aviary._aviary`, the native half of the Python package `aviary`: aviary's vector
//! environments ([`vector_env`]), checkpoint reading ([`checkpoint`]) and the orchard DAgger
//! runtime's learner and rollout halves for Ray ([`orchard_runtime`]), with the GIL released
//! while physics, rendering and training run. The Gymnasium classes, the HTTP client and the
//! conveniences are Python, in `python/python/aviary/`.

mod checkpoint;
mod errors;
mod orchard_runtime;
mod vector_env;

use pyo3::prelude::*;

/// The module `aviary._aviary`.
#[pymodule]
fn _aviary(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<vector_env::NativeVectorEnv>()?;
    m.add_class::<orchard_runtime::OrchardLearner>()?;
    m.add_class::<orchard_runtime::OrchardRollout>()?;
    m.add_function(wrap_pyfunction!(checkpoint::read_checkpoint, m)?)?;
    Ok(())
}
