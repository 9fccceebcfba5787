//! A job's view of a training run's progress: stages, progress and metrics become job events
//! (and the stored progress), and cancellation is the job's stop request.

use std::sync::atomic::Ordering;

use aviary_learners::pipeline::Progress;
use aviary_proto::events::JobEvent;

use super::scheduler::JobContext;
use crate::storage::now;

/// [`Progress`] of a job.
pub struct JobProgress<'a> {
    ctx: &'a JobContext,
    stage: String,
    total: u64,
    last_write: f64,
    batch: u64,
}

impl<'a> JobProgress<'a> {
    /// Progress of `ctx`'s job; `batch` is the samples per `train/cross_entropy` report step
    /// (counted into the server's training-sample counter).
    pub fn new(ctx: &'a JobContext, batch: u64) -> Self {
        Self {
            ctx,
            stage: String::new(),
            total: 1,
            last_write: 0.0,
            batch,
        }
    }
}

impl Progress for JobProgress<'_> {
    fn stage(&mut self, name: &str, total: u64) {
        self.stage = name.to_string();
        self.total = total.max(1);
        let _ = self.ctx.hub.store.set_progress(&self.ctx.job.id, name, 0.0);
        self.ctx.emit(&JobEvent::Stage {
            stage: name.to_string(),
            total,
            time: now(),
        });
    }
    fn update(&mut self, done: u64, message: &str) {
        let t = now();
        if t - self.last_write > 0.5 {
            self.last_write = t;
            let p = (done as f64 / self.total as f64).clamp(0.0, 1.0);
            let _ = self
                .ctx
                .hub
                .store
                .set_progress(&self.ctx.job.id, &self.stage, p);
            self.ctx.emit(&JobEvent::Progress {
                stage: self.stage.clone(),
                done,
                total: self.total,
                message: message.to_string(),
                time: t,
            });
        }
    }
    fn log(&mut self, line: &str) {
        tracing::info!(job = %self.ctx.job.id, "{line}");
        self.ctx.log(line);
    }
    fn metric(&mut self, name: &str, step: u64, value: f64) {
        if name == "train/cross_entropy" {
            // Reported every 100 steps.
            self.ctx
                .hub
                .train_samples
                .fetch_add(100 * self.batch, Ordering::Relaxed);
        }
        self.ctx.emit(&JobEvent::Metric {
            name: name.to_string(),
            step,
            value,
            time: now(),
        });
    }
    fn cancelled(&self) -> bool {
        self.ctx.stop_requested()
    }
}
