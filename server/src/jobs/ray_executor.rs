//! Jobs with `"executor": "ray"`: submitted to a Ray cluster through the Ray Jobs REST API
//! (the dashboard's `/api/jobs/`), with the aviary job id as the Ray `submission_id`, so a
//! retried submission or a restarted server finds the same Ray job instead of starting
//! another. The Ray job's driver (`python -m aviary.ray_driver`) starts the learner and
//! rollout actors and reports events, checkpoint files and episodes back through the
//! `/v1/jobs/{id}/remote/...` routes, so clients see a Ray job as a local one. This side
//! only submits, follows the Ray job's status, stops it on cancel, and re-attaches after a
//! restart.

use std::time::{Duration, Instant};

use super::hub::JobContext;
use super::job_error::JobError;
use super::ray_cluster::RayCluster;

/// How often the Ray job's status is read.
const POLL: Duration = Duration::from_millis(1000);
/// How long a stopped Ray job may take to report `STOPPED`.
const STOP_WAIT: Duration = Duration::from_secs(60);
/// Ray log lines quoted in a failed job's error.
const LOG_TAIL_LINES: usize = 20;

/// Runs the job of `ctx` on `cluster`: submits it unless Ray already has it (a restart
/// re-attaches), then follows it to its end. Cancelling stops the Ray job; a server shutdown
/// leaves it running (the job stays `running` and is re-attached on the next start).
pub fn run(ctx: &JobContext, cluster: &RayCluster) -> Result<(), JobError> {
    let id = ctx.job.id.as_str();
    match cluster.status(id)? {
        Some(s) => ctx.log(format!(
            "re-attached to Ray job {id} ({}) at {}",
            s.status, cluster.dashboard
        )),
        None => {
            cluster.submit(id)?;
            ctx.log(format!(
                "submitted to the Ray cluster at {} as Ray job {id}",
                cluster.dashboard
            ));
        }
    }
    let mut last = String::new();
    loop {
        if ctx.stop_requested() {
            if ctx
                .hub
                .shutting_down
                .load(std::sync::atomic::Ordering::Relaxed)
            {
                // The Ray job goes on; the next start re-attaches to it.
                return Err(JobError::Cancelled);
            }
            return stop(ctx, cluster);
        }
        let Some(s) = cluster.status(id)? else {
            return Err(JobError::Failed(format!(
                "Ray job {id} disappeared from the cluster at {}",
                cluster.dashboard
            )));
        };
        if s.status != last {
            ctx.log(format!("Ray job {id}: {}", s.status));
            last = s.status.clone();
        }
        match s.status.as_str() {
            "SUCCEEDED" => return Ok(()),
            "FAILED" | "STOPPED" => {
                let tail = cluster.log_tail(id, LOG_TAIL_LINES);
                return Err(JobError::Failed(format!(
                    "Ray job {id} {}: {}{}",
                    s.status.to_lowercase(),
                    s.message,
                    if tail.is_empty() {
                        String::new()
                    } else {
                        format!("\n{tail}")
                    }
                )));
            }
            _ => std::thread::sleep(POLL),
        }
    }
}

/// Stops Ray job of `ctx` and waits (bounded) until Ray reports it ended.
fn stop(ctx: &JobContext, cluster: &RayCluster) -> Result<(), JobError> {
    let id = ctx.job.id.as_str();
    cluster.stop(id)?;
    let t0 = Instant::now();
    while t0.elapsed() < STOP_WAIT {
        if cluster.status(id)?.is_none_or(|s| s.is_terminal()) {
            ctx.log(format!("Ray job {id} stopped"));
            return Err(JobError::Cancelled);
        }
        std::thread::sleep(Duration::from_millis(250));
    }
    Err(JobError::Failed(format!(
        "Ray job {id} did not stop within {} s",
        STOP_WAIT.as_secs()
    )))
}
