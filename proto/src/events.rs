//! The events of a job's stream (`GET /v1/jobs/{id}/events`): each Server-Sent Event's
//! `data:` is one [`JobEvent`] as JSON, its `id:` the event's sequence number in the job.

use serde::{Deserialize, Serialize};

use crate::EpisodeSummary;
use crate::jobs::JobState;

/// One event of a job, tagged by `type`. Every event carries `time`, Unix seconds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(tag = "type", rename_all = "kebab-case")]
pub enum JobEvent {
    /// The job changed state (the first event is `queued`; the stream ends after a terminal
    /// state).
    State {
        /// The new state.
        state: JobState,
        /// Why it failed (`failed` only).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        error: Option<String>,
        /// When, Unix seconds.
        time: f64,
    },
    /// A stage of the job's pipeline started.
    Stage {
        /// Its name (`teacher-data`, `segmenter`, `student`, `dagger`, `eval`, ...).
        stage: String,
        /// Units of work it will do (steps, episodes).
        total: u64,
        /// When, Unix seconds.
        time: f64,
    },
    /// Progress within the current stage (at most about twice a second).
    Progress {
        /// The stage.
        stage: String,
        /// Units done.
        done: u64,
        /// Units in all.
        total: u64,
        /// A short human-readable status.
        message: String,
        /// When, Unix seconds.
        time: f64,
    },
    /// A line of the job's log.
    Log {
        /// The text.
        line: String,
        /// When, Unix seconds.
        time: f64,
    },
    /// One point of a metric's history (`GET /v1/jobs/{id}/metrics?name=`).
    Metric {
        /// Its name (`train/cross_entropy`, `eval/success_overall`, ...).
        name: String,
        /// The optimizer step or episode count it belongs to.
        step: u64,
        /// The value; `null` when it is not a finite number.
        #[schema(value_type = Option<f64>)]
        value: f64,
        /// When, Unix seconds.
        time: f64,
    },
    /// An episode was flown and logged (`GET /v1/jobs/{id}/episodes/{index}`).
    Episode {
        /// Its number among the job's logged episodes.
        index: u64,
        /// Its result (boxed: it is several times larger than the other events).
        summary: Box<EpisodeSummary>,
        /// When, Unix seconds.
        time: f64,
    },
    /// The job's final report (orchard jobs: the learner's `report.json`).
    Result {
        /// The report.
        #[schema(value_type = Object)]
        report: serde_json::Value,
        /// When, Unix seconds.
        time: f64,
    },
}

impl JobEvent {
    /// The event's Unix time.
    pub fn time(&self) -> f64 {
        match self {
            JobEvent::State { time, .. }
            | JobEvent::Stage { time, .. }
            | JobEvent::Progress { time, .. }
            | JobEvent::Log { time, .. }
            | JobEvent::Metric { time, .. }
            | JobEvent::Episode { time, .. }
            | JobEvent::Result { time, .. } => *time,
        }
    }

    /// Whether this is a terminal state change (the stream's last event).
    pub fn is_terminal(&self) -> bool {
        matches!(self, JobEvent::State { state, .. } if state.is_terminal())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn events_serialise_with_their_type_tag() {
        let e = JobEvent::State {
            state: JobState::Failed,
            error: Some("boom".into()),
            time: 1.5,
        };
        let v = serde_json::to_value(&e).unwrap_or_default();
        assert_eq!(
            v,
            serde_json::json!({"type": "state", "state": "failed", "error": "boom", "time": 1.5})
        );
        assert!(e.is_terminal());
        let m: JobEvent = serde_json::from_value(
            serde_json::json!({"type": "metric", "name": "a", "step": 3, "value": 0.5, "time": 2.0}),
        )
        .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(m.time(), 2.0);
        assert!(!m.is_terminal());
    }
}
