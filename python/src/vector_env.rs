//! `NativeVectorEnv`: [`aviary_sim::vector_env::VectorEnv`] for Python. Observations cross
//! into numpy without a copy: each batch buffer built in Rust becomes the array's memory.

use std::sync::Mutex;

use numpy::ndarray::{Array1, Array2, Array3, Array4};
use numpy::{IntoPyArray, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

use aviary_proto::WorldKind;
use aviary_sim::vector_env::{
    CLASS_NAMES, EndedEpisode, Observations, STATE_NAMES, VectorEnv, VectorEnvConfig,
};

use crate::errors;

/// Many aviary episodes of one world family, stepped and rendered together (see
/// `aviary.envs.AviaryVectorEnv` for the Gymnasium face of it).
#[pyclass(module = "aviary._aviary")]
pub struct NativeVectorEnv {
    // A mutex so the environment can be stepped with the GIL released from `&self`.
    env: Mutex<VectorEnv>,
    num_envs: usize,
    width: u32,
    height: u32,
    mask: bool,
    depth: bool,
    world: WorldKind,
    action_names: Vec<&'static str>,
    action_low: Vec<f32>,
    action_high: Vec<f32>,
    action_period_s: f64,
}

fn shape_error(e: impl std::fmt::Display) -> PyErr {
    PyRuntimeError::new_err(format!("observation batch has the wrong size: {e}"))
}

impl NativeVectorEnv {
    fn locked(&self) -> PyResult<std::sync::MutexGuard<'_, VectorEnv>> {
        self.env
            .lock()
            .map_err(|_| PyRuntimeError::new_err("the environment panicked in an earlier call"))
    }

    /// The observation dict: numpy arrays that own the Rust buffers.
    fn observations<'py>(&self, py: Python<'py>, o: Observations) -> PyResult<Bound<'py, PyDict>> {
        let (n, h, w) = (self.num_envs, self.height as usize, self.width as usize);
        let d = PyDict::new(py);
        let rgb = Array4::from_shape_vec((n, h, w, 3), o.rgb).map_err(shape_error)?;
        d.set_item("rgb", rgb.into_pyarray(py))?;
        if let Some(mask) = o.mask {
            let mask = Array3::from_shape_vec((n, h, w), mask).map_err(shape_error)?;
            d.set_item("mask", mask.into_pyarray(py))?;
        }
        if let Some(depth) = o.depth {
            let depth = Array3::from_shape_vec((n, h, w), depth).map_err(shape_error)?;
            d.set_item("depth", depth.into_pyarray(py))?;
        }
        let state = Array2::from_shape_vec((n, STATE_NAMES.len()), o.state).map_err(shape_error)?;
        d.set_item("state", state.into_pyarray(py))?;
        if self.world.is_arena() {
            d.set_item("instruction", PyTuple::new(py, o.instructions)?)?;
        }
        Ok(d)
    }
}

fn summary_json(e: &EndedEpisode) -> PyResult<String> {
    let mut v = serde_json::to_value(&e.summary)
        .map_err(|err| PyRuntimeError::new_err(format!("episode summary: {err}")))?;
    if let Some(map) = v.as_object_mut() {
        map.insert("episode_return".into(), e.episode_return.into());
    }
    Ok(v.to_string())
}

#[pymethods]
impl NativeVectorEnv {
    /// `world` is `arena-cage`, `arena-large` or `orchard`; `config_json` a
    /// `VectorEnvConfig` as JSON (every field optional); sub-environment `i` starts at seed
    /// `seed + i`.
    #[new]
    #[pyo3(signature = (world, num_envs, seed = 0, config_json = "{}"))]
    fn new(
        py: Python<'_>,
        world: &str,
        num_envs: usize,
        seed: u64,
        config_json: &str,
    ) -> PyResult<Self> {
        let kind = WorldKind::parse(world).ok_or_else(|| {
            PyValueError::new_err(format!(
                "world: {world:?} is not one of arena-cage, arena-large, orchard"
            ))
        })?;
        let config = VectorEnvConfig::from_json(config_json)
            .map_err(|f| PyValueError::new_err(f.to_string()))?;
        let (mask, depth) = (config.mask, config.depth);
        let i = config.vision.intrinsics;
        let env = py
            .detach(move || VectorEnv::new(kind, config, num_envs, seed))
            .map_err(errors::vector_env)?;
        let space = env.action_space().clone();
        let action_period_s = env.episodes().next().map_or(0.0, |e| e.action_period());
        Ok(Self {
            env: Mutex::new(env),
            num_envs,
            width: i.width,
            height: i.height,
            mask,
            depth,
            world: kind,
            action_names: space.names,
            action_low: space.low,
            action_high: space.high,
            action_period_s,
        })
    }

    /// Number of sub-environments.
    #[getter]
    fn num_envs(&self) -> usize {
        self.num_envs
    }

    /// Image width, pixels.
    #[getter]
    fn width(&self) -> u32 {
        self.width
    }

    /// Image height, pixels.
    #[getter]
    fn height(&self) -> u32 {
        self.height
    }

    /// Whether observations carry `mask`.
    #[getter]
    fn has_mask(&self) -> bool {
        self.mask
    }

    /// Whether observations carry `depth`.
    #[getter]
    fn has_depth(&self) -> bool {
        self.depth
    }

    /// The world family's spelling.
    #[getter]
    fn world(&self) -> &'static str {
        self.world.as_str()
    }

    /// Names (with units) of the action components.
    #[getter]
    fn action_names(&self) -> Vec<&'static str> {
        self.action_names.clone()
    }

    /// Lower action bounds.
    #[getter]
    fn action_low(&self) -> Vec<f32> {
        self.action_low.clone()
    }

    /// Upper action bounds.
    #[getter]
    fn action_high(&self) -> Vec<f32> {
        self.action_high.clone()
    }

    /// Sim time between actions (and frames), seconds.
    #[getter]
    fn action_period_s(&self) -> f64 {
        self.action_period_s
    }

    /// Names (with units) of the `state` observation's components.
    #[getter]
    fn state_names(&self) -> Vec<&'static str> {
        STATE_NAMES.to_vec()
    }

    /// Class names of mask values 1, 2, ... (0 is sky).
    #[getter]
    fn class_names(&self) -> Vec<&'static str> {
        CLASS_NAMES.to_vec()
    }

    /// New episodes everywhere; `seeds` has one entry per sub-environment (`None`: the next
    /// seed of its sequence) or is empty. Returns the observation dict.
    fn reset<'py>(&self, py: Python<'py>, seeds: Vec<Option<u64>>) -> PyResult<Bound<'py, PyDict>> {
        let obs = py.detach(|| self.locked()?.reset(&seeds).map_err(errors::vector_env))?;
        self.observations(py, obs)
    }

    /// One step: `actions` is `(num_envs, action_dim)` float32. Returns
    /// `(observations, rewards, terminated, truncated, ended)` where `ended[i]` is the JSON
    /// summary of the episode that ended in sub-environment `i` on this step, or `None`.
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &self,
        py: Python<'py>,
        actions: PyReadonlyArray2<'py, f32>,
    ) -> PyResult<(
        Bound<'py, PyDict>,
        Bound<'py, numpy::PyArray1<f32>>,
        Bound<'py, numpy::PyArray1<bool>>,
        Bound<'py, numpy::PyArray1<bool>>,
        Vec<Option<String>>,
    )> {
        let shape = actions.shape();
        if shape != [self.num_envs, self.action_low.len()] {
            return Err(PyValueError::new_err(format!(
                "actions: needs shape ({}, {}), got {shape:?}",
                self.num_envs,
                self.action_low.len()
            )));
        }
        let flat: Vec<f32> = actions.as_array().iter().copied().collect();
        let t = py.detach(|| self.locked()?.step(&flat).map_err(errors::vector_env))?;
        let ended = t
            .ended
            .iter()
            .map(|e| e.as_ref().map(summary_json).transpose())
            .collect::<PyResult<Vec<_>>>()?;
        Ok((
            self.observations(py, t.observations)?,
            Array1::from_vec(t.rewards).into_pyarray(py),
            Array1::from_vec(t.terminated).into_pyarray(py),
            Array1::from_vec(t.truncated).into_pyarray(py),
            ended,
        ))
    }
}
