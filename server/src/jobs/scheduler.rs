//! The scheduler: queued jobs start in submission order while fewer than `max_running` run;
//! each runs on a blocking thread, reports through [`JobContext`] (events are stored, then
//! broadcast to SSE subscribers), and stops within a step of its cancel flag being set.
//! On start, jobs the previous process left `running` are queued again and resume from
//! their checkpoints.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use aviary_proto::events::JobEvent;
use aviary_proto::jobs::{Executor, Job, JobState};

use crate::storage::now;

use super::hub::{Hub, JobContext};
use super::job_error::JobError;
use super::kinds;

/// Threads each job's rayon pool gets: the machine's cores split between the jobs that may
/// run at once (at least one each).
pub fn job_threads(max_running: usize) -> usize {
    let cores = std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get);
    (cores / max_running.max(1)).max(1)
}

/// The queue runner: starts queued jobs, at most `max_running` at once.
pub struct Scheduler {
    hub: Arc<Hub>,
    max_running: usize,
    running: Arc<AtomicU64>,
}

impl Scheduler {
    /// A scheduler running at most `max_running` jobs at once.
    pub fn new(hub: Arc<Hub>, max_running: usize) -> Self {
        Self {
            hub,
            max_running,
            running: Arc::new(AtomicU64::new(0)),
        }
    }

    /// Requeues jobs a previous process left running (they resume from checkpoints).
    pub fn recover(&self) {
        if let Ok((jobs, _)) = self.hub.store.list(Some(JobState::Running), 0, 1_000_000) {
            for j in jobs {
                tracing::info!(job = %j.id, "requeueing a job the last run left running");
                let line = if j.spec.executor == Executor::Ray {
                    "server restarted; re-attaching to the job's Ray job"
                } else {
                    "server restarted; resuming from the last checkpoint"
                };
                self.hub.emit(
                    &j.id,
                    &JobEvent::Log {
                        line: line.into(),
                        time: now(),
                    },
                );
                self.hub.set_state(&j.id, JobState::Queued, None);
            }
        }
    }

    /// Jobs running now.
    pub fn running(&self) -> Arc<AtomicU64> {
        self.running.clone()
    }

    /// Runs forever, starting queued jobs as slots free up.
    pub async fn run(self) {
        loop {
            if !self.hub.shutting_down.load(Ordering::Relaxed) {
                // Ray jobs run on the cluster, not on this machine's cores: they start at
                // once and take no local slot.
                if let Ok(queued) = self.hub.store.queued() {
                    for job in queued {
                        if job.spec.executor == Executor::Ray {
                            self.start(job, false);
                        }
                    }
                }
                while (self.running.load(Ordering::Relaxed) as usize) < self.max_running {
                    let Ok(queued) = self.hub.store.queued() else {
                        break;
                    };
                    let Some(job) = queued
                        .into_iter()
                        .find(|j| j.spec.executor == Executor::Local)
                    else {
                        break;
                    };
                    self.start(job, true);
                }
            }
            tokio::select! {
                _ = self.hub.wake.notified() => {}
                _ = tokio::time::sleep(std::time::Duration::from_millis(500)) => {}
            }
        }
    }

    /// Starts `job` on a blocking thread; `local` jobs count against `max_running`.
    fn start(&self, job: Job, local: bool) {
        let hub = self.hub.clone();
        let flag = Arc::new(AtomicBool::new(false));
        if let Ok(mut m) = hub.cancel.lock() {
            m.insert(job.id.clone(), flag.clone());
        }
        hub.set_state(&job.id, JobState::Running, None);
        if local {
            self.running.fetch_add(1, Ordering::Relaxed);
        }
        let running = self.running.clone();
        let id = job.id.clone();
        let dir = hub.job_dir(&id);
        let ctx = JobContext {
            hub: hub.clone(),
            job,
            dir,
            cancel: flag.clone(),
        };
        let threads = job_threads(self.max_running);
        let ray = ctx.job.spec.executor == Executor::Ray;
        tokio::task::spawn_blocking(move || {
            // Each job's parallel work (episodes, rendering batches, the CPU learner) runs in
            // its own rayon pool, so concurrent jobs share the cores instead of all claiming
            // them through the global pool.
            let run = || kinds::run(&ctx);
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .thread_name(|i| format!("aviary-job-{i}"))
                .build();
            let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| match &pool {
                Ok(p) => p.install(run),
                Err(_) => run(),
            }));
            let hub = ctx.hub.clone();
            let shutting_down = hub.shutting_down.load(Ordering::Relaxed);
            match result {
                Ok(Ok(())) => hub.set_state(&id, JobState::Succeeded, None),
                Ok(Err(JobError::Cancelled)) if flag.load(Ordering::Relaxed) => {
                    hub.set_state(&id, JobState::Cancelled, None)
                }
                // Interrupted by shutdown: stays running, resumes on the next start.
                Ok(Err(JobError::Cancelled)) if shutting_down => {
                    let line = if ray {
                        "server shutting down; the Ray job goes on and is re-attached on the next start"
                    } else {
                        "server shutting down; checkpointed"
                    };
                    hub.emit(
                        &id,
                        &JobEvent::Log {
                            line: line.into(),
                            time: now(),
                        },
                    );
                }
                Ok(Err(e)) => hub.set_state(&id, JobState::Failed, Some(&e.to_string())),
                Err(_) => hub.set_state(&id, JobState::Failed, Some("the job panicked")),
            }
            if let Ok(mut m) = hub.cancel.lock() {
                m.remove(&id);
            }
            if local {
                running.fetch_sub(1, Ordering::Relaxed);
            }
            hub.wake();
        });
    }
}
