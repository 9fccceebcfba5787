//! Reading a checkpoint directory for Python: `config.json` verified by the learners' own
//! loader (format version, every file's size and SHA-256), and `model.safetensors` as numpy
//! arrays named by module path.

use std::path::PathBuf;

use numpy::IntoPyArray;
use numpy::ndarray::{ArrayD, IxDyn};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use safetensors::{Dtype, SafeTensors};

fn little_endian<const N: usize, T>(bytes: &[u8], from: fn([u8; N]) -> T) -> Vec<T> {
    bytes
        .chunks_exact(N)
        .map(|c| {
            let mut a = [0u8; N];
            a.copy_from_slice(c);
            from(a)
        })
        .collect()
}

fn array<'py, T: numpy::Element>(
    py: Python<'py>,
    shape: &[usize],
    values: Vec<T>,
) -> PyResult<Bound<'py, PyAny>> {
    let a = ArrayD::from_shape_vec(IxDyn(shape), values)
        .map_err(|e| PyRuntimeError::new_err(format!("tensor shape: {e}")))?;
    Ok(a.into_pyarray(py).into_any())
}

/// `(config_json, tensors)` of the checkpoint directory `path`: the verified `config.json`
/// as text and a dict of numpy arrays from `model.safetensors`.
#[pyfunction]
pub fn read_checkpoint<'py>(
    py: Python<'py>,
    path: PathBuf,
) -> PyResult<(String, Bound<'py, PyDict>)> {
    let (config, bytes) = py.detach(|| {
        let config = aviary_learners::checkpoint::load_config(&path)
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        let weights = path.join("model.safetensors");
        let bytes = std::fs::read(&weights)
            .map_err(|e| PyValueError::new_err(format!("{}: {e}", weights.display())))?;
        let text = serde_json::to_string(&config)
            .map_err(|e| PyRuntimeError::new_err(format!("checkpoint config: {e}")))?;
        Ok::<_, PyErr>((text, bytes))
    })?;
    let tensors = SafeTensors::deserialize(&bytes).map_err(|e| {
        PyValueError::new_err(format!(
            "{}: not a safetensors file: {e}",
            path.join("model.safetensors").display()
        ))
    })?;
    let out = PyDict::new(py);
    let mut names: Vec<String> = tensors.names().into_iter().map(str::to_string).collect();
    names.sort();
    for name in names {
        let t = tensors
            .tensor(&name)
            .map_err(|e| PyValueError::new_err(format!("tensor {name}: {e}")))?;
        let (shape, data) = (t.shape(), t.data());
        let value = match t.dtype() {
            Dtype::F32 => array(py, shape, little_endian(data, f32::from_le_bytes))?,
            Dtype::F64 => array(py, shape, little_endian(data, f64::from_le_bytes))?,
            Dtype::I64 => array(py, shape, little_endian(data, i64::from_le_bytes))?,
            Dtype::I32 => array(py, shape, little_endian(data, i32::from_le_bytes))?,
            Dtype::U8 => array(py, shape, data.to_vec())?,
            other => {
                return Err(PyValueError::new_err(format!(
                    "tensor {name}: dtype {other:?} is not supported"
                )));
            }
        };
        out.set_item(name, value)?;
    }
    Ok((config, out))
}
