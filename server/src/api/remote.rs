//! Routes a remote job's driver (`python -m aviary.ray_driver` on a Ray cluster) reports
//! through, so the job's events, checkpoint files and episode logs land where a local job's
//! do and every client (SSE, downloads, the web UI) sees no difference. Only jobs with
//! `"executor": "ray"` that are `running` accept reports; anything else answers 409, which
//! tells a driver whose job was cancelled or finished to stop.

use std::sync::Mutex;

use aviary_proto::events::JobEvent;
use aviary_proto::jobs::{ApiError, Executor, Job, JobState};
use aviary_proto::{EpisodeRecord, FieldError};
use axum::Json;
use axum::body::Bytes;
use axum::extract::State;
use axum::http::StatusCode;
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

use super::AppState;
use super::error::{Error, from_json_error};
use super::extract::{ApiPath, ApiQuery, bad_parameter};
use super::jobs::{EpisodePath, JobPath};
use crate::jobs::episode_logging::log_episode;
use crate::jobs::job_error::JobError;
use crate::jobs::job_kind::field_error;
use crate::jobs::kinds::orchard::config as orchard_config;
use crate::storage::now;

/// Largest checkpoint file a driver may upload, bytes.
pub const FILE_LIMIT: usize = 1 << 30;

/// Serialises the check-and-record of report sequence numbers.
static SEQ_LOCK: Mutex<()> = Mutex::new(());

/// What a remote driver needs to run a job.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct RemoteTask {
    /// The job kind.
    pub kind: aviary_proto::jobs::JobKind,
    /// The learner's full configuration, with the job's seed (an orchard
    /// `OrchardTrainConfig`).
    #[schema(value_type = Object)]
    pub config: serde_json::Value,
    /// Rollout actors to start.
    pub rollout_actors: usize,
    /// Logical CPUs per actor.
    pub actor_cpus: f64,
}

/// A batch of a driver's job events.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RemoteEvents {
    /// The driver's batch number, increasing from 0; a batch whose number was already
    /// accepted is acknowledged and dropped (a retry after a lost answer).
    pub seq: u64,
    /// The events, as `GET /v1/jobs/{id}/events` sends them (every type but `state`, which
    /// only the server sets).
    pub events: Vec<JobEvent>,
}

/// Answer to a report.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct RemoteAck {
    /// Events stored (0 for a repeated batch).
    pub stored: usize,
    /// Whether the batch had been accepted before.
    pub duplicate: bool,
}

/// Query of a file upload.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct FileQuery {
    /// Path inside the job's run directory (`student/step-000100/model.safetensors`):
    /// `/`-separated names of `A-Z a-z 0-9 . _ -`, none starting with `.`.
    pub path: String,
}

/// The job `id` if it is a running Ray job.
fn running_remote(app: &AppState, id: &str) -> Result<Job, Error> {
    let job = app
        .hub
        .store
        .job(id)
        .map_err(Error::internal)?
        .ok_or_else(|| Error::no_job(id))?;
    if job.spec.executor != Executor::Ray {
        return Err(Error::new(
            StatusCode::CONFLICT,
            "not_remote",
            format!("job {id:?} runs locally, not on Ray"),
        ));
    }
    if job.state == JobState::Queued {
        // A restarted server requeues its Ray jobs before re-attaching to them.
        return Err(Error::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "reattaching",
            format!("job {id:?} is being re-attached to its Ray job; retry"),
        ));
    }
    if job.state != JobState::Running {
        return Err(Error::new(
            StatusCode::CONFLICT,
            "not_running",
            format!("job {id:?} is {}", job.state.as_str()),
        ));
    }
    Ok(job)
}

/// Checks an upload path: relative, `/`-separated plain names.
pub fn check_path(path: &str) -> Result<(), String> {
    let parts: Vec<&str> = path.split('/').collect();
    if path.len() > 512 || parts.len() > 8 {
        return Err("at most 512 characters in at most 8 names".into());
    }
    for p in parts {
        if p.is_empty() || p.starts_with('.') {
            return Err("names must be non-empty and must not start with '.'".into());
        }
        if !p
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-'))
        {
            return Err(format!("{p:?} has characters outside A-Z a-z 0-9 . _ -"));
        }
    }
    Ok(())
}

/// `GET /v1/jobs/{id}/remote/task`: what the job's Ray driver runs.
#[utoipa::path(get, path = "/jobs/{id}/remote/task", tag = "remote", params(JobPath),
    responses(
        (status = 200, description = "The learner configuration and actor counts", body = RemoteTask),
        (status = 401, description = "Missing or wrong bearer token", body = ApiError),
        (status = 404, description = "No such job", body = ApiError),
        (status = 409, description = "Not a running Ray job", body = ApiError),
        (status = 503, description = "The job is being re-attached after a restart: retry", body = ApiError),
    ),
    security(("bearer" = [])))]
pub async fn task(
    State(app): State<AppState>,
    ApiPath(JobPath { id }): ApiPath<JobPath>,
) -> Result<Json<RemoteTask>, Error> {
    let job = running_remote(&app, &id)?;
    let cfg = orchard_config(&job.spec).map_err(Error::field)?;
    let ray = job.spec.ray.clone().unwrap_or_default();
    Ok(Json(RemoteTask {
        kind: job.kind.clone(),
        config: serde_json::to_value(&cfg).map_err(Error::internal)?,
        rollout_actors: ray.rollout_actors,
        actor_cpus: ray.actor_cpus,
    }))
}

fn seq_file(app: &AppState, id: &str) -> std::path::PathBuf {
    app.hub.job_dir(id).join("remote").join("last_seq")
}

/// `POST /v1/jobs/{id}/remote/events`: the driver's events become the job's.
#[utoipa::path(post, path = "/jobs/{id}/remote/events", tag = "remote", params(JobPath),
    request_body = RemoteEvents,
    responses(
        (status = 200, description = "Stored (or a repeated batch, dropped)", body = RemoteAck),
        (status = 400, description = "Malformed JSON", body = ApiError),
        (status = 401, description = "Missing or wrong bearer token", body = ApiError),
        (status = 404, description = "No such job", body = ApiError),
        (status = 409, description = "Not a running Ray job: the driver should stop", body = ApiError),
        (status = 503, description = "The job is being re-attached after a restart: retry", body = ApiError),
        (status = 413, description = "Body over the server's limit", body = ApiError),
        (status = 422, description = "A field is missing or invalid (named in `field`)", body = ApiError),
    ),
    security(("bearer" = [])))]
pub async fn events(
    State(app): State<AppState>,
    ApiPath(JobPath { id }): ApiPath<JobPath>,
    body: Result<Bytes, axum::extract::rejection::BytesRejection>,
) -> Result<Json<RemoteAck>, Error> {
    let body = body.map_err(|e| Error::new(e.status(), "bad_body", e.body_text()))?;
    running_remote(&app, &id)?;
    let value: serde_json::Value =
        serde_json::from_slice(&body).map_err(|e| from_json_error(&e))?;
    let batch: RemoteEvents =
        serde_path_to_error::deserialize(&value).map_err(|e| Error::field(field_error("", e)))?;
    if let Some(i) = batch
        .events
        .iter()
        .position(|e| matches!(e, JobEvent::State { .. }))
    {
        return Err(Error::field(FieldError::new(
            format!("events[{i}].type"),
            "\"state\" is set by the server, not reported",
        )));
    }
    let _guard = SEQ_LOCK.lock().map_err(Error::internal)?;
    let path = seq_file(&app, &id);
    let last: Option<u64> = std::fs::read_to_string(&path)
        .ok()
        .and_then(|t| t.trim().parse().ok());
    if last.is_some_and(|l| batch.seq <= l) {
        return Ok(Json(RemoteAck {
            stored: 0,
            duplicate: true,
        }));
    }
    for e in &batch.events {
        app.hub.record(&id, e);
    }
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(Error::internal)?;
    }
    crate::storage::write_atomic(&path, batch.seq.to_string().as_bytes())
        .map_err(Error::internal)?;
    Ok(Json(RemoteAck {
        stored: batch.events.len(),
        duplicate: false,
    }))
}

/// `PUT /v1/jobs/{id}/remote/files?path=...`: one file of the remote run directory (a
/// checkpoint's files, the report), written atomically where a local run writes it, so
/// `GET /v1/jobs/{id}/checkpoints` lists it.
#[utoipa::path(put, path = "/jobs/{id}/remote/files", tag = "remote", params(JobPath, FileQuery),
    request_body(content = Vec<u8>, content_type = "application/octet-stream"),
    responses(
        (status = 204, description = "Stored"),
        (status = 400, description = "A bad `path`", body = ApiError),
        (status = 401, description = "Missing or wrong bearer token", body = ApiError),
        (status = 404, description = "No such job", body = ApiError),
        (status = 409, description = "Not a running Ray job: the driver should stop", body = ApiError),
        (status = 503, description = "The job is being re-attached after a restart: retry", body = ApiError),
        (status = 413, description = "Body over the upload limit", body = ApiError),
    ),
    security(("bearer" = [])))]
pub async fn file(
    State(app): State<AppState>,
    ApiPath(JobPath { id }): ApiPath<JobPath>,
    ApiQuery(FileQuery { path }): ApiQuery<FileQuery>,
    body: Result<Bytes, axum::extract::rejection::BytesRejection>,
) -> Result<StatusCode, Error> {
    let body = body.map_err(|e| Error::new(e.status(), "bad_body", e.body_text()))?;
    running_remote(&app, &id)?;
    check_path(&path).map_err(|m| bad_parameter("path", m))?;
    let dest = app.hub.job_dir(&id).join("run").join(&path);
    tokio::task::spawn_blocking(move || {
        if let Some(dir) = dest.parent() {
            std::fs::create_dir_all(dir)?;
        }
        crate::storage::write_atomic(&dest, &body)
    })
    .await
    .map_err(Error::internal)?
    .map_err(Error::internal)?;
    Ok(StatusCode::NO_CONTENT)
}

/// `POST /v1/jobs/{id}/remote/episodes/{n}`: episode `n` of the final policy as a record;
/// the server renders it into the job's MCAP episode log `n` (as a local job's) and emits
/// its `episode` event.
#[utoipa::path(post, path = "/jobs/{id}/remote/episodes/{n}", tag = "remote", params(EpisodePath),
    request_body = Object,
    responses(
        (status = 204, description = "Logged"),
        (status = 400, description = "Malformed JSON", body = ApiError),
        (status = 401, description = "Missing or wrong bearer token", body = ApiError),
        (status = 404, description = "No such job", body = ApiError),
        (status = 409, description = "Not a running Ray job: the driver should stop", body = ApiError),
        (status = 503, description = "The job is being re-attached after a restart: retry", body = ApiError),
        (status = 413, description = "Body over the server's limit", body = ApiError),
        (status = 422, description = "Not an episode record (the field is named)", body = ApiError),
    ),
    security(("bearer" = [])))]
pub async fn episode(
    State(app): State<AppState>,
    ApiPath(EpisodePath { id, n }): ApiPath<EpisodePath>,
    body: Result<Bytes, axum::extract::rejection::BytesRejection>,
) -> Result<StatusCode, Error> {
    let body = body.map_err(|e| Error::new(e.status(), "bad_body", e.body_text()))?;
    let job = running_remote(&app, &id)?;
    if n >= 10_000 {
        return Err(bad_parameter("n", "must be below 10000"));
    }
    let value: serde_json::Value =
        serde_json::from_slice(&body).map_err(|e| from_json_error(&e))?;
    let rec: EpisodeRecord =
        serde_path_to_error::deserialize(&value).map_err(|e| Error::field(field_error("", e)))?;
    let cfg = orchard_config(&job.spec).map_err(Error::field)?;
    let dir = app.hub.job_dir(&id).join("episodes");
    let summary = rec.summary.clone();
    tokio::task::spawn_blocking(move || -> Result<(), JobError> {
        std::fs::create_dir_all(&dir).map_err(|e| JobError::Failed(e.to_string()))?;
        let mut renderer =
            aviary_sim::render::Renderer::new().map_err(|e| JobError::Failed(e.to_string()))?;
        log_episode(
            &mut renderer,
            &rec,
            &cfg.vision,
            &dir.join(format!("{n:06}.mcap")),
        )
    })
    .await
    .map_err(Error::internal)?
    .map_err(Error::internal)?;
    app.hub.emit(
        &id,
        &JobEvent::Episode {
            index: n as u64,
            summary: Box::new(summary),
            time: now(),
        },
    );
    Ok(StatusCode::NO_CONTENT)
}

#[cfg(test)]
mod tests {
    use super::check_path;

    #[test]
    fn upload_paths_stay_inside_the_run_directory() {
        for ok in [
            "report.json",
            "student/step-000010/model.safetensors",
            "segmenter/config.json",
        ] {
            assert!(check_path(ok).is_ok(), "{ok}");
        }
        for bad in [
            "",
            "/etc/passwd",
            "../x",
            "a/../../x",
            "a//b",
            ".hidden",
            "a/.tmp-1/x",
            "a b",
            "a\\b",
        ] {
            assert!(check_path(bad).is_err(), "{bad}");
        }
    }
}
