//! A job's view of a training run's progress: stages, progress and metrics become job events
//! (and the stored progress), and cancellation is the job's stop request.

use std::sync::atomic::Ordering;

use aviary_learners::pipeline::{JobEvents, Progress};

use super::hub::JobContext;

/// [`Progress`] of a job.
pub struct JobProgress<'a> {
    ctx: &'a JobContext,
    events: JobEvents,
    batch: u64,
}

impl<'a> JobProgress<'a> {
    /// Progress of `ctx`'s job; `batch` is the samples per `train/cross_entropy` report step
    /// (counted into the server's training-sample counter).
    pub fn new(ctx: &'a JobContext, batch: u64) -> Self {
        Self {
            ctx,
            events: JobEvents::default(),
            batch,
        }
    }
}

impl Progress for JobProgress<'_> {
    fn stage(&mut self, name: &str, total: u64) {
        let e = self.events.stage(name, total);
        self.ctx.hub.record(&self.ctx.job.id, &e);
    }
    fn update(&mut self, done: u64, message: &str) {
        if let Some(e) = self.events.update(done, message) {
            self.ctx.hub.record(&self.ctx.job.id, &e);
        }
    }
    fn log(&mut self, line: &str) {
        tracing::info!(job = %self.ctx.job.id, "{line}");
        self.ctx.emit(&self.events.log(line));
    }
    fn metric(&mut self, name: &str, step: u64, value: f64) {
        if name == "train/cross_entropy" {
            // Reported every 100 steps.
            self.ctx
                .hub
                .train_samples
                .fetch_add(100 * self.batch, Ordering::Relaxed);
        }
        self.ctx.emit(&self.events.metric(name, step, value));
    }
    fn cancelled(&self) -> bool {
        self.ctx.stop_requested()
    }
}
