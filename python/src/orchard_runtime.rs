//! The orchard DAgger runtime's two halves for processes that aviary does not start itself
//! (Ray actors, `aviary.ray_driver`): [`OrchardLearner`] runs the whole training run in a
//! background thread and exposes its weight publications and sample queue as bytes;
//! [`OrchardRollout`] flies DAgger rounds with published weights. Whatever carries the bytes
//! between them (Ray's object store) needs no knowledge of the networks.

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;

use aviary_learners::LearnError;
use aviary_learners::orchard::OrchardTrainConfig;
use aviary_learners::orchard::dagger::{RemoteRollout, RolloutHost};
use aviary_learners::orchard::pipeline::{
    load_networks, record_student_episodes, train_orchard_with,
};
use aviary_learners::pipeline::{JobEvents, Progress};
use aviary_learners::runtime::RuntimeError;
use aviary_learners::runtime::cancel::Cancel;
use aviary_learners::runtime::samples::{SampleBatch, SampleChannel};
use aviary_learners::runtime::weights::{WeightChannel, Weights};
use aviary_learners::runtime::worker::WorkerReport;
use aviary_proto::events::JobEvent;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};

/// How often the stage handle checks whether DAgger's learner has finished.
const STAGE_POLL: Duration = Duration::from_millis(50);

/// A sample batch as Python carries it: `(worker, round, weights_version, header, payload)`.
type BatchTuple = (String, u64, u64, Vec<u8>, Vec<u8>);

/// A sample batch handed to Python, its byte fields as `bytes`.
type PyBatch<'py> = (String, u64, u64, Bound<'py, PyBytes>, Bound<'py, PyBytes>);

/// The channels of the DAgger stage in progress.
#[derive(Clone)]
struct Stage {
    weights: Arc<dyn WeightChannel>,
    samples: Arc<dyn SampleChannel>,
    cancel: Cancel,
    first_round: u64,
}

/// What the training thread and the Python methods share.
#[derive(Default)]
struct Shared {
    /// Job events (JSON) not yet polled.
    events: Mutex<Vec<String>>,
    /// Set by `cancel()`: the run stops at its next check and checkpoints.
    cancel: AtomicBool,
    /// The DAgger stage, while one runs.
    stage: Mutex<Option<Stage>>,
    /// Batches accepted into the sample queue.
    batches_in: AtomicU64,
    /// Weight versions those batches flew with.
    versions_in: Mutex<std::collections::BTreeSet<u64>>,
    /// `Ok(result JSON)` or `Err(message)` once the run has ended.
    outcome: Mutex<Option<Result<String, String>>>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

impl Shared {
    fn push(&self, event: &JobEvent) {
        if let Ok(text) = serde_json::to_string(event) {
            lock(&self.events).push(text);
        }
    }
}

/// Progress as job events, the same ones a local job emits.
struct EventProgress {
    shared: Arc<Shared>,
    events: JobEvents,
}

impl Progress for EventProgress {
    fn stage(&mut self, name: &str, total: u64) {
        self.shared.push(&self.events.stage(name, total));
    }
    fn update(&mut self, done: u64, message: &str) {
        if let Some(e) = self.events.update(done, message) {
            self.shared.push(&e);
        }
    }
    fn log(&mut self, line: &str) {
        self.shared.push(&self.events.log(line));
    }
    fn metric(&mut self, name: &str, step: u64, value: f64) {
        self.shared.push(&self.events.metric(name, step, value));
    }
    fn cancelled(&self) -> bool {
        self.shared.cancel.load(Ordering::Relaxed)
    }
}

/// The host of rollouts that Python drives: it only makes the stage's channels reachable.
struct ExternalRollouts {
    shared: Arc<Shared>,
}

impl RolloutHost for ExternalRollouts {
    fn start(
        &self,
        _cfg: &OrchardTrainConfig,
        weights: Arc<dyn WeightChannel>,
        samples: Arc<dyn SampleChannel>,
        cancel: Cancel,
        first_round: u64,
    ) -> JoinHandle<Result<WorkerReport, LearnError>> {
        *lock(&self.shared.stage) = Some(Stage {
            weights,
            samples,
            cancel: cancel.clone(),
            first_round,
        });
        let shared = self.shared.clone();
        let before = shared.batches_in.load(Ordering::Relaxed);
        std::thread::spawn(move || {
            while !cancel.is_cancelled() {
                std::thread::sleep(STAGE_POLL);
            }
            *lock(&shared.stage) = None;
            Ok(WorkerReport {
                rounds: shared.batches_in.load(Ordering::Relaxed) - before,
                loads: lock(&shared.versions_in).len() as u64,
                ..WorkerReport::default()
            })
        })
    }
}

fn parse_config(config_json: &str) -> PyResult<OrchardTrainConfig> {
    let de = &mut serde_json::Deserializer::from_str(config_json);
    let cfg: OrchardTrainConfig = serde_path_to_error::deserialize(de)
        .map_err(|e| PyValueError::new_err(format!("config.{}: {}", e.path(), e.inner())))?;
    cfg.validate()
        .map_err(|e| PyValueError::new_err(format!("config.{}: {}", e.field, e.problem)))?;
    Ok(asynchronous(cfg))
}

/// The Ray runtime's rollout actors fly whenever they are free, so its DAgger is
/// asynchronous whatever the config's default says (the server refuses jobs that ask for
/// synchronous DAgger on Ray).
fn asynchronous(mut cfg: OrchardTrainConfig) -> OrchardTrainConfig {
    cfg.dagger.synchronous = false;
    cfg
}

/// The whole run, as [`OrchardLearner::start`]'s thread performs it: training, the final
/// metrics as events, and a few recorded episodes of the final student.
fn run(
    cfg: &OrchardTrainConfig,
    out: &std::path::Path,
    shared: &Arc<Shared>,
) -> Result<String, LearnError> {
    let (device, _) = aviary_learners::device::select(None)?;
    let mut progress = EventProgress {
        shared: shared.clone(),
        events: JobEvents::default(),
    };
    let host = ExternalRollouts {
        shared: shared.clone(),
    };
    let report = train_orchard_with(cfg, out, &device, &mut progress, &host)?;
    for (name, v) in report.final_metrics() {
        progress.metric(name, report.steps, v);
    }
    let (_, nets, _) = load_networks(out, &device)?;
    let records = record_student_episodes(cfg, &nets, 1, &device)?;
    serde_json::to_string(&serde_json::json!({"report": report, "episodes": records})).map_err(
        |e| LearnError::Data {
            path: "result".into(),
            problem: e.to_string(),
        },
    )
}

/// An orchard training run whose DAgger rollouts are flown elsewhere.
///
/// `start()` runs teacher demonstrations, segmenter, imitation, DAgger and evaluation in a
/// background thread, writing the usual run directory (checkpoints, dataset, report) under
/// `out_dir`. During DAgger, `latest_weights()` hands out the newest publication and `send()`
/// queues a round flown by an [`OrchardRollout`]. `poll()` returns the run's job events as
/// JSON; `outcome()` its result once finished.
#[pyclass(frozen, module = "aviary._aviary")]
pub struct OrchardLearner {
    cfg: OrchardTrainConfig,
    out: PathBuf,
    shared: Arc<Shared>,
    thread: Mutex<Option<JoinHandle<()>>>,
}

#[pymethods]
impl OrchardLearner {
    /// A learner for `config_json` (an `OrchardTrainConfig`), writing into `out_dir`.
    #[new]
    fn new(config_json: &str, out_dir: PathBuf) -> PyResult<Self> {
        Ok(Self {
            cfg: parse_config(config_json)?,
            out: out_dir,
            shared: Arc::new(Shared::default()),
            thread: Mutex::new(None),
        })
    }

    /// Starts the run in a background thread (once; a second call is an error).
    fn start(&self) -> PyResult<()> {
        let mut slot = lock(&self.thread);
        if slot.is_some() {
            return Err(PyRuntimeError::new_err("the learner was already started"));
        }
        let (cfg, out, shared) = (self.cfg.clone(), self.out.clone(), self.shared.clone());
        *slot = Some(std::thread::spawn(move || {
            let result = run(&cfg, &out, &shared).map_err(|e| e.to_string());
            *lock(&shared.outcome) = Some(result);
        }));
        Ok(())
    }

    /// The job events since the last call, as JSON strings, oldest first.
    fn poll(&self) -> Vec<String> {
        std::mem::take(&mut *lock(&self.shared.events))
    }

    /// The first DAgger round to fly while DAgger runs (later rounds count on from it), else
    /// `None`.
    fn dagger_first_round(&self) -> Option<u64> {
        lock(&self.shared.stage).as_ref().map(|s| s.first_round)
    }

    /// `(version, step, {part: safetensors bytes})` of the newest publication if it is newer
    /// than `seen`, else `None` (also outside DAgger).
    #[pyo3(signature = (seen=None))]
    fn latest_weights<'py>(
        &self,
        py: Python<'py>,
        seen: Option<u64>,
    ) -> PyResult<Option<(u64, u64, Bound<'py, PyDict>)>> {
        let Some(stage) = lock(&self.shared.stage).clone() else {
            return Ok(None);
        };
        let latest = stage
            .weights
            .latest()
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        let Some(w) = latest.filter(|w| seen.is_none_or(|s| w.version > s)) else {
            return Ok(None);
        };
        let parts = PyDict::new(py);
        for (name, bytes) in &w.parts {
            parts.set_item(name, PyBytes::new(py, bytes))?;
        }
        Ok(Some((w.version, w.step, parts)))
    }

    /// Queues one round's batch (an [`OrchardRollout::fly`] result), waiting while the queue
    /// is full. `False` when no DAgger stage takes it any more (the batch is dropped, as a
    /// local worker's last round is).
    fn send(&self, py: Python<'_>, batch: BatchTuple) -> PyResult<bool> {
        let Some(stage) = lock(&self.shared.stage).clone() else {
            return Ok(false);
        };
        let (worker, round, weights_version, header, payload) = batch;
        let batch = SampleBatch {
            worker,
            round,
            weights_version,
            header,
            payload,
        };
        let shared = self.shared.clone();
        py.detach(move || match stage.samples.send(batch, &stage.cancel) {
            Ok(()) => {
                shared.batches_in.fetch_add(1, Ordering::Relaxed);
                lock(&shared.versions_in).insert(weights_version);
                Ok(true)
            }
            Err(RuntimeError::Cancelled) => Ok(false),
            Err(e) => Err(PyRuntimeError::new_err(e.to_string())),
        })
    }

    /// Asks the run to stop at its next check (it checkpoints first).
    fn cancel(&self) {
        self.shared.cancel.store(true, Ordering::Relaxed);
    }

    /// Whether the run has ended (finished, failed or cancelled).
    fn finished(&self) -> bool {
        lock(&self.shared.outcome).is_some()
    }

    /// The result JSON (`{"report": ..., "episodes": [EpisodeRecord, ...]}`) once the run has
    /// finished, `None` while it runs; raises `RuntimeError` with the failure otherwise.
    fn outcome(&self) -> PyResult<Option<String>> {
        match lock(&self.shared.outcome).as_ref() {
            None => Ok(None),
            Some(Ok(text)) => Ok(Some(text.clone())),
            Some(Err(e)) => Err(PyRuntimeError::new_err(e.clone())),
        }
    }
}

/// One DAgger rollout worker: `fly(weights, round)` flies round `round` with a publication
/// from [`OrchardLearner::latest_weights`] and returns the batch for
/// [`OrchardLearner::send`]. Rendering and inference run with the GIL released.
#[pyclass(frozen, module = "aviary._aviary")]
pub struct OrchardRollout {
    /// Boxed: the renderer's state asks for 64-byte alignment, more than Python's allocator
    /// gives the objects pyo3 builds in place.
    inner: Mutex<Box<RemoteRollout>>,
}

#[pymethods]
impl OrchardRollout {
    /// A worker for `config_json` (the learner's `OrchardTrainConfig`).
    #[new]
    fn new(py: Python<'_>, config_json: &str) -> PyResult<Self> {
        let cfg = parse_config(config_json)?;
        let inner = py
            .detach(|| RemoteRollout::new(cfg))
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        Ok(Self {
            inner: Mutex::new(Box::new(inner)),
        })
    }

    /// Flies round `round` with `weights = (version, step, {part: bytes})`; returns
    /// `(worker, round, weights_version, header, payload)`.
    fn fly<'py>(
        &self,
        py: Python<'py>,
        weights: (u64, u64, HashMap<String, Vec<u8>>),
        round: u64,
    ) -> PyResult<PyBatch<'py>> {
        let (version, step, parts) = weights;
        let mut parts: Vec<(String, Arc<Vec<u8>>)> =
            parts.into_iter().map(|(n, b)| (n, Arc::new(b))).collect();
        parts.sort_by(|a, b| a.0.cmp(&b.0));
        let w = Weights {
            version,
            step,
            parts,
        };
        let batch = py
            .detach(|| lock(&self.inner).fly(&w, round))
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        Ok((
            batch.worker,
            batch.round,
            batch.weights_version,
            PyBytes::new(py, &batch.header),
            PyBytes::new(py, &batch.payload),
        ))
    }
}
