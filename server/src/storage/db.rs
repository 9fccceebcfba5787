//! The job database: one SQLite file in the data directory (WAL journal, every write in a
//! transaction), holding jobs, their events (state changes, metrics, logs, episodes) and the
//! order they happened in.

use std::path::Path;
use std::sync::Mutex;

use aviary_proto::jobs::{Job, JobKind, JobSpec, JobState, MetricPoint};
use rusqlite::{Connection, OptionalExtension, params};

/// Errors of the store.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// SQLite failed.
    #[error("database: {0}")]
    Sql(#[from] rusqlite::Error),
    /// A stored row could not be decoded.
    #[error("corrupt row: {0}")]
    Corrupt(String),
}

/// One stored event.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredEvent {
    /// Per-job sequence number, from 1 (the SSE event id).
    pub seq: u64,
    /// The event as JSON (always has `"type"`).
    pub data: serde_json::Value,
}

/// The database.
pub struct Store {
    conn: Mutex<Connection>,
}

const SCHEMA: &str = "
CREATE TABLE IF NOT EXISTS jobs (
    id TEXT PRIMARY KEY,
    kind TEXT NOT NULL,
    state TEXT NOT NULL,
    spec TEXT NOT NULL,
    created_at REAL NOT NULL,
    started_at REAL,
    finished_at REAL,
    error TEXT,
    progress REAL NOT NULL DEFAULT 0,
    stage TEXT
);
CREATE INDEX IF NOT EXISTS jobs_state ON jobs(state, created_at);
CREATE TABLE IF NOT EXISTS events (
    job_id TEXT NOT NULL REFERENCES jobs(id) ON DELETE CASCADE,
    seq INTEGER NOT NULL,
    kind TEXT NOT NULL,
    name TEXT,
    data TEXT NOT NULL,
    PRIMARY KEY (job_id, seq)
);
CREATE INDEX IF NOT EXISTS events_metric ON events(job_id, kind, name);
CREATE TABLE IF NOT EXISTS objects (
    name TEXT PRIMARY KEY,
    phrases TEXT NOT NULL,
    images INTEGER NOT NULL,
    content_hash TEXT NOT NULL,
    created_at REAL NOT NULL
);
";

/// A state-change event as stored.
fn state_event(state: JobState, error: Option<&str>, time: f64) -> serde_json::Value {
    serde_json::to_value(aviary_proto::events::JobEvent::State {
        state,
        error: error.map(str::to_string),
        time,
    })
    .unwrap_or_default()
}

/// Seconds since the Unix epoch.
pub fn now() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

fn job_from_row(row: &rusqlite::Row<'_>) -> rusqlite::Result<(Job, String)> {
    let spec_text: String = row.get(3)?;
    let kind: String = row.get(1)?;
    let state: String = row.get(2)?;
    let conversion = |e: serde_json::Error| {
        rusqlite::Error::FromSqlConversionFailure(3, rusqlite::types::Type::Text, Box::new(e))
    };
    let mut value: serde_json::Value = serde_json::from_str(&spec_text).map_err(conversion)?;
    // Earlier builds stored a missing config as `null`; the API always answers an object.
    if value.get("config").is_some_and(serde_json::Value::is_null) {
        value["config"] = serde_json::json!({});
    }
    let spec: JobSpec = serde_json::from_value(value).map_err(conversion)?;
    let bad = |what: &str, v: &str| {
        rusqlite::Error::FromSqlConversionFailure(
            1,
            rusqlite::types::Type::Text,
            format!("unknown {what} {v:?}").into(),
        )
    };
    Ok((
        Job {
            id: row.get(0)?,
            kind: JobKind::new(kind),
            state: JobState::parse(&state).ok_or_else(|| bad("state", &state))?,
            spec,
            created_at: row.get(4)?,
            started_at: row.get(5)?,
            finished_at: row.get(6)?,
            error: row.get(7)?,
            progress: row.get(8)?,
            stage: row.get(9)?,
        },
        spec_text,
    ))
}

const JOB_COLUMNS: &str =
    "id, kind, state, spec, created_at, started_at, finished_at, error, progress, stage";

impl Store {
    /// Opens (creating if needed) the database at `path`.
    pub fn open(path: &Path) -> Result<Self, StoreError> {
        let conn = Connection::open(path)?;
        conn.pragma_update(None, "journal_mode", "WAL")?;
        conn.pragma_update(None, "synchronous", "NORMAL")?;
        conn.pragma_update(None, "foreign_keys", "ON")?;
        conn.busy_timeout(std::time::Duration::from_secs(5))?;
        conn.execute_batch(SCHEMA)?;
        Ok(Self {
            conn: Mutex::new(conn),
        })
    }

    pub(super) fn with<T>(
        &self,
        f: impl FnOnce(&mut Connection) -> Result<T, StoreError>,
    ) -> Result<T, StoreError> {
        let mut c = self
            .conn
            .lock()
            .map_err(|_| StoreError::Corrupt("database lock poisoned".into()))?;
        f(&mut c)
    }

    /// Inserts a queued job and its first event; returns the stored job, or the existing one
    /// when `id` exists with the same spec (`Ok(Err(existing))` when the spec differs).
    pub fn insert_job(&self, id: &str, spec: &JobSpec) -> Result<Result<Job, Job>, StoreError> {
        let spec_text =
            serde_json::to_string(spec).map_err(|e| StoreError::Corrupt(e.to_string()))?;
        self.with(|c| {
            let tx = c.transaction()?;
            let existing = tx
                .query_row(
                    &format!("SELECT {JOB_COLUMNS} FROM jobs WHERE id = ?1"),
                    params![id],
                    job_from_row,
                )
                .optional()?;
            if let Some((job, text)) = existing {
                return Ok(if text == spec_text { Ok(job) } else { Err(job) });
            }
            let t = now();
            tx.execute(
                "INSERT INTO jobs (id, kind, state, spec, created_at) VALUES (?1, ?2, 'queued', ?3, ?4)",
                params![id, spec.kind.as_str(), spec_text, t],
            )?;
            let ev = state_event(JobState::Queued, None, t);
            tx.execute(
                "INSERT INTO events (job_id, seq, kind, data) VALUES (?1, 1, 'state', ?2)",
                params![id, ev.to_string()],
            )?;
            tx.commit()?;
            Ok(Ok(Job {
                id: id.to_string(),
                kind: spec.kind.clone(),
                state: JobState::Queued,
                spec: spec.clone(),
                created_at: t,
                started_at: None,
                finished_at: None,
                error: None,
                progress: 0.0,
                stage: None,
            }))
        })
    }

    /// The job `id`.
    pub fn job(&self, id: &str) -> Result<Option<Job>, StoreError> {
        self.with(|c| {
            Ok(c.query_row(
                &format!("SELECT {JOB_COLUMNS} FROM jobs WHERE id = ?1"),
                params![id],
                job_from_row,
            )
            .optional()?
            .map(|(j, _)| j))
        })
    }

    /// Jobs (optionally in `state`), newest first, and how many match.
    pub fn list(
        &self,
        state: Option<JobState>,
        offset: usize,
        limit: usize,
    ) -> Result<(Vec<Job>, usize), StoreError> {
        self.with(|c| {
            let st = state.map(JobState::as_str);
            let total: i64 = c.query_row(
                "SELECT COUNT(*) FROM jobs WHERE (?1 IS NULL OR state = ?1)",
                params![st],
                |r| r.get(0),
            )?;
            let mut q = c.prepare_cached(&format!(
                "SELECT {JOB_COLUMNS} FROM jobs WHERE (?1 IS NULL OR state = ?1) ORDER BY created_at DESC, id LIMIT ?2 OFFSET ?3"
            ))?;
            let jobs = q
                .query_map(params![st, limit as i64, offset as i64], job_from_row)?
                .map(|r| r.map(|(j, _)| j))
                .collect::<Result<Vec<_>, _>>()?;
            Ok((jobs, total as usize))
        })
    }

    /// Queued jobs, oldest first.
    pub fn queued(&self) -> Result<Vec<Job>, StoreError> {
        let (mut jobs, _) = self.list(Some(JobState::Queued), 0, 1_000_000)?;
        jobs.reverse();
        Ok(jobs)
    }

    /// Jobs in `state`.
    pub fn count(&self, state: JobState) -> Result<usize, StoreError> {
        Ok(self.list(Some(state), 0, 0)?.1)
    }

    /// Appends an event to job `id` and returns its sequence number.
    pub fn append_event(&self, id: &str, data: &serde_json::Value) -> Result<u64, StoreError> {
        let kind = data
            .get("type")
            .and_then(|v| v.as_str())
            .unwrap_or("event")
            .to_string();
        let name = data
            .get("name")
            .and_then(|v| v.as_str())
            .map(str::to_string);
        self.with(|c| {
            let tx = c.transaction()?;
            let seq: i64 = tx.query_row(
                "SELECT COALESCE(MAX(seq), 0) + 1 FROM events WHERE job_id = ?1",
                params![id],
                |r| r.get(0),
            )?;
            tx.execute(
                "INSERT INTO events (job_id, seq, kind, name, data) VALUES (?1, ?2, ?3, ?4, ?5)",
                params![id, seq, kind, name, data.to_string()],
            )?;
            tx.commit()?;
            Ok(seq as u64)
        })
    }

    /// Sets the state of job `id` (with its timestamps and error) and records the change as
    /// an event in the same transaction; returns the event's sequence number and data.
    pub fn set_state(
        &self,
        id: &str,
        state: JobState,
        error: Option<&str>,
    ) -> Result<(u64, serde_json::Value), StoreError> {
        self.with(|c| {
            let tx = c.transaction()?;
            let t = now();
            match state {
                JobState::Running => tx.execute(
                    "UPDATE jobs SET state = ?2, started_at = ?3, error = NULL WHERE id = ?1",
                    params![id, state.as_str(), t],
                )?,
                s if s.is_terminal() => tx.execute(
                    "UPDATE jobs SET state = ?2, finished_at = ?3, error = ?4 WHERE id = ?1",
                    params![id, state.as_str(), t, error],
                )?,
                _ => tx.execute(
                    "UPDATE jobs SET state = ?2 WHERE id = ?1",
                    params![id, state.as_str()],
                )?,
            };
            let seq: i64 = tx.query_row(
                "SELECT COALESCE(MAX(seq), 0) + 1 FROM events WHERE job_id = ?1",
                params![id],
                |r| r.get(0),
            )?;
            let ev = state_event(state, error, t);
            tx.execute(
                "INSERT INTO events (job_id, seq, kind, data) VALUES (?1, ?2, 'state', ?3)",
                params![id, seq, ev.to_string()],
            )?;
            tx.commit()?;
            Ok((seq as u64, ev))
        })
    }

    /// Records the current stage and its progress (not an event).
    pub fn set_progress(&self, id: &str, stage: &str, progress: f64) -> Result<(), StoreError> {
        self.with(|c| {
            c.execute(
                "UPDATE jobs SET stage = ?2, progress = ?3 WHERE id = ?1",
                params![id, stage, progress],
            )?;
            Ok(())
        })
    }

    /// Events of job `id` after sequence number `after`.
    pub fn events_after(&self, id: &str, after: u64) -> Result<Vec<StoredEvent>, StoreError> {
        self.with(|c| {
            let mut q = c.prepare_cached(
                "SELECT seq, data FROM events WHERE job_id = ?1 AND seq > ?2 ORDER BY seq",
            )?;
            let rows = q.query_map(params![id, after as i64], |r| {
                Ok((r.get::<_, i64>(0)?, r.get::<_, String>(1)?))
            })?;
            rows.map(|r| {
                let (seq, text) = r?;
                let data =
                    serde_json::from_str(&text).map_err(|e| StoreError::Corrupt(e.to_string()))?;
                Ok(StoredEvent {
                    seq: seq as u64,
                    data,
                })
            })
            .collect()
        })
    }

    /// The history of metric `name` of job `id`.
    pub fn metric(&self, id: &str, name: &str) -> Result<Vec<MetricPoint>, StoreError> {
        self.with(|c| {
            let mut q = c.prepare_cached(
                "SELECT data FROM events WHERE job_id = ?1 AND kind = 'metric' AND name = ?2 ORDER BY seq",
            )?;
            let rows = q.query_map(params![id, name], |r| r.get::<_, String>(0))?;
            rows.map(|r| {
                let v: serde_json::Value =
                    serde_json::from_str(&r?).map_err(|e| StoreError::Corrupt(e.to_string()))?;
                Ok(MetricPoint {
                    step: v["step"].as_u64().unwrap_or(0),
                    value: v["value"].as_f64().unwrap_or(f64::NAN),
                    time: v["time"].as_f64().unwrap_or(0.0),
                })
            })
            .collect()
        })
    }

    /// Text log lines of job `id` (its `log` events).
    pub fn log_lines(&self, id: &str) -> Result<Vec<String>, StoreError> {
        self.with(|c| {
            let mut q = c.prepare_cached(
                "SELECT data FROM events WHERE job_id = ?1 AND kind IN ('log', 'state') ORDER BY seq",
            )?;
            let rows = q.query_map(params![id], |r| r.get::<_, String>(0))?;
            rows.map(|r| {
                let v: serde_json::Value =
                    serde_json::from_str(&r?).map_err(|e| StoreError::Corrupt(e.to_string()))?;
                Ok(match v["type"].as_str() {
                    Some("state") => format!(
                        "[{:.3}] state {}{}",
                        v["time"].as_f64().unwrap_or(0.0),
                        v["state"].as_str().unwrap_or("?"),
                        v["error"].as_str().map(|e| format!(": {e}")).unwrap_or_default()
                    ),
                    _ => format!(
                        "[{:.3}] {}",
                        v["time"].as_f64().unwrap_or(0.0),
                        v["line"].as_str().unwrap_or("")
                    ),
                })
            })
            .collect()
        })
    }

    /// Deletes job `id` and its events.
    pub fn delete(&self, id: &str) -> Result<bool, StoreError> {
        self.with(|c| {
            let tx = c.transaction()?;
            tx.execute("DELETE FROM events WHERE job_id = ?1", params![id])?;
            let n = tx.execute("DELETE FROM jobs WHERE id = ?1", params![id])?;
            tx.commit()?;
            Ok(n > 0)
        })
    }
}
