//! What every job shares and sees: the [`Hub`] (stores, the live event channel, counters,
//! the Ray cluster) and one running job's [`JobContext`].

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use aviary_proto::events::JobEvent;
use aviary_proto::jobs::{Job, JobState};
use tokio::sync::{Notify, broadcast};

use crate::storage::{ObjectStore, Store, now};

/// An event as broadcast to subscribers: job, sequence number, JSON.
#[derive(Debug, Clone)]
pub struct LiveEvent {
    /// Job id.
    pub job: String,
    /// Sequence number (the SSE id).
    pub seq: u64,
    /// The event.
    pub data: serde_json::Value,
}

/// What jobs and handlers share: the store, the live event channel, cancel flags, counters.
pub struct Hub {
    /// The database.
    pub store: Store,
    /// The few-shot object database (rows in `store`, crops in `<data>/objects/`).
    pub objects: ObjectStore,
    /// Where job directories live (`<data>/jobs/<id>/`).
    pub jobs_dir: PathBuf,
    /// Live events of every job.
    pub events: broadcast::Sender<LiveEvent>,
    pub(super) cancel: Mutex<HashMap<String, Arc<AtomicBool>>>,
    pub(super) wake: Notify,
    /// Episodes flown by jobs since start.
    pub episodes: AtomicU64,
    /// Training samples processed since start (student steps x batch).
    pub train_samples: AtomicU64,
    /// Set when the server shuts down: running jobs stop at their next checkpoint and stay
    /// `running` in the database, to resume on the next start.
    pub shutting_down: AtomicBool,
    /// The Ray cluster `"executor": "ray"` jobs run on (`serve --ray-address`), if any.
    pub ray: std::sync::OnceLock<super::ray_cluster::RayCluster>,
}

impl Hub {
    /// A hub over `store` and `objects`.
    pub fn new(store: Store, objects: ObjectStore, jobs_dir: PathBuf) -> Arc<Self> {
        let (events, _) = broadcast::channel(65_536);
        Arc::new(Self {
            store,
            objects,
            jobs_dir,
            events,
            cancel: Mutex::new(HashMap::new()),
            wake: Notify::new(),
            episodes: AtomicU64::new(0),
            train_samples: AtomicU64::new(0),
            shutting_down: AtomicBool::new(false),
            ray: std::sync::OnceLock::new(),
        })
    }

    /// The directory of job `id`.
    pub fn job_dir(&self, id: &str) -> PathBuf {
        self.jobs_dir.join(id)
    }

    /// Stores an event of job `id` and broadcasts it.
    pub fn emit(&self, id: &str, event: &JobEvent) {
        let data = match serde_json::to_value(event) {
            Ok(v) => v,
            Err(e) => {
                tracing::error!(job = id, "serialising an event: {e}");
                return;
            }
        };
        match self.store.append_event(id, &data) {
            Ok(seq) => {
                let _ = self.events.send(LiveEvent {
                    job: id.to_string(),
                    seq,
                    data,
                });
            }
            Err(e) => tracing::error!(job = id, "storing an event: {e}"),
        }
    }

    /// Stores and broadcasts an event of job `id`, and for `stage` and `progress` events the
    /// job's stored stage and progress (what `GET /v1/jobs/{id}` shows).
    pub fn record(&self, id: &str, event: &JobEvent) {
        match event {
            JobEvent::Stage { stage, .. } => {
                let _ = self.store.set_progress(id, stage, 0.0);
            }
            JobEvent::Progress {
                stage, done, total, ..
            } => {
                let p = (*done as f64 / (*total).max(1) as f64).clamp(0.0, 1.0);
                let _ = self.store.set_progress(id, stage, p);
            }
            _ => {}
        }
        self.emit(id, event);
    }

    /// Sets a job's state, storing and broadcasting the change.
    pub fn set_state(&self, id: &str, state: JobState, error: Option<&str>) {
        match self.store.set_state(id, state, error) {
            Ok((seq, data)) => {
                let _ = self.events.send(LiveEvent {
                    job: id.to_string(),
                    seq,
                    data,
                });
            }
            Err(e) => tracing::error!(job = id, "storing a state change: {e}"),
        }
    }

    /// Asks job `id` to stop; a queued job is cancelled at once. Returns the job afterwards.
    pub fn cancel(&self, id: &str) -> Option<Job> {
        let job = self.store.job(id).ok().flatten()?;
        match job.state {
            JobState::Queued => self.set_state(id, JobState::Cancelled, None),
            JobState::Running => {
                if let Ok(m) = self.cancel.lock()
                    && let Some(flag) = m.get(id)
                {
                    flag.store(true, Ordering::Relaxed);
                }
            }
            _ => {}
        }
        self.store.job(id).ok().flatten()
    }

    /// Wakes the scheduler (a job was queued or ended).
    pub fn wake(&self) {
        self.wake.notify_one();
    }
}

/// What a running job sees.
pub struct JobContext {
    /// The hub.
    pub hub: Arc<Hub>,
    /// The job.
    pub job: Job,
    /// Its directory.
    pub dir: PathBuf,
    pub(super) cancel: Arc<AtomicBool>,
}

impl JobContext {
    /// Whether the job should stop (cancelled or the server is shutting down).
    pub fn stop_requested(&self) -> bool {
        self.cancel.load(Ordering::Relaxed) || self.hub.shutting_down.load(Ordering::Relaxed)
    }

    /// Stores and broadcasts an event.
    pub fn emit(&self, event: &JobEvent) {
        self.hub.emit(&self.job.id, event);
    }

    /// Stores and broadcasts a log line.
    pub fn log(&self, line: impl Into<String>) {
        self.emit(&JobEvent::Log {
            line: line.into(),
            time: now(),
        });
    }
}
