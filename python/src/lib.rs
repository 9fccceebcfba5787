//! `aviary._aviary`, the native half of the Python package `aviary`: aviary's vector
//! environments ([`vector_env`]) and checkpoint reading ([`checkpoint`]), with the GIL released
//! while physics and rendering run. The Gymnasium classes, the HTTP client and the
//! conveniences are Python, in `python/python/aviary/`.

mod checkpoint;
mod errors;
mod vector_env;

use pyo3::prelude::*;

/// The module `aviary._aviary`.
#[pymodule]
fn _aviary(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<vector_env::NativeVectorEnv>()?;
    m.add_function(wrap_pyfunction!(checkpoint::read_checkpoint, m)?)?;
    Ok(())
}
