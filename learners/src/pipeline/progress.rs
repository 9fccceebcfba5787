//! How a run reports what it is doing, and how it is asked to stop.

use crate::LearnError;

/// Progress reporting of a run (the CLI draws bars; the server emits job events; tests
/// ignore it).
pub trait Progress {
    /// A stage starts with `total` units of work.
    fn stage(&mut self, name: &str, total: u64);
    /// `done` units of the current stage are finished; `message` says how it goes.
    fn update(&mut self, done: u64, message: &str);
    /// A line for the log.
    fn log(&mut self, line: &str);
    /// A named scalar for the metric history (`step` is the learner's step, or the stage's
    /// progress).
    fn metric(&mut self, _name: &str, _step: u64, _value: f64) {}
    /// Whether the run should stop now (checked between steps; the run returns
    /// [`LearnError::Cancelled`] after its last checkpoint).
    fn cancelled(&self) -> bool {
        false
    }
}

/// Progress that goes nowhere.
pub struct Silent;

impl Progress for Silent {
    fn stage(&mut self, _: &str, _: u64) {}
    fn update(&mut self, _: u64, _: &str) {}
    fn log(&mut self, _: &str) {}
}

/// [`LearnError::Cancelled`] when `progress` asks the run to stop.
pub fn check_cancelled(progress: &dyn Progress) -> Result<(), LearnError> {
    if progress.cancelled() {
        Err(LearnError::Cancelled)
    } else {
        Ok(())
    }
}
