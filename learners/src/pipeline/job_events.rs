//! [`Progress`](super::Progress) calls as job events: what the server streams for a local run
//! and what a remote run's driver reports, built in one place so both read the same.

use aviary_proto::events::JobEvent;

/// Least seconds between two `progress` events of a stage (updates in between are dropped;
/// a stage sends hundreds per second otherwise).
pub const PROGRESS_EVERY_S: f64 = 0.5;

/// Unix time, seconds.
pub fn unix_now() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// Turns a run's progress calls into [`JobEvent`]s, keeping the current stage and thinning
/// `progress` events to one per [`PROGRESS_EVERY_S`].
#[derive(Debug, Clone)]
pub struct JobEvents {
    stage: String,
    total: u64,
    last_progress: f64,
}

impl Default for JobEvents {
    fn default() -> Self {
        Self {
            stage: String::new(),
            total: 1,
            last_progress: 0.0,
        }
    }
}

impl JobEvents {
    /// A `stage` event; later `progress` events count towards its `total`.
    pub fn stage(&mut self, name: &str, total: u64) -> JobEvent {
        self.stage = name.to_string();
        self.total = total.max(1);
        JobEvent::Stage {
            stage: name.to_string(),
            total,
            time: unix_now(),
        }
    }

    /// A `progress` event of the current stage, unless one went out less than
    /// [`PROGRESS_EVERY_S`] ago.
    pub fn update(&mut self, done: u64, message: &str) -> Option<JobEvent> {
        let t = unix_now();
        if t - self.last_progress <= PROGRESS_EVERY_S {
            return None;
        }
        self.last_progress = t;
        Some(JobEvent::Progress {
            stage: self.stage.clone(),
            done,
            total: self.total,
            message: message.to_string(),
            time: t,
        })
    }

    /// A `log` event.
    pub fn log(&self, line: &str) -> JobEvent {
        JobEvent::Log {
            line: line.to_string(),
            time: unix_now(),
        }
    }

    /// A `metric` event.
    pub fn metric(&self, name: &str, step: u64, value: f64) -> JobEvent {
        JobEvent::Metric {
            name: name.to_string(),
            step,
            value,
            time: unix_now(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn progress_belongs_to_the_current_stage_and_is_thinned() {
        let mut ev = JobEvents::default();
        assert!(matches!(
            ev.stage("dagger", 0),
            JobEvent::Stage { total: 0, .. }
        ));
        let first = ev.update(3, "x");
        assert!(
            matches!(&first, Some(JobEvent::Progress { stage, done: 3, total: 1, .. }) if stage == "dagger"),
            "{first:?}"
        );
        // The next update within the interval is dropped.
        assert!(ev.update(4, "y").is_none());
    }
}
