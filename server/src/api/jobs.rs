//! Job routes: submit, list, get, cancel, delete, metrics, logs, checkpoints, episodes.

use std::path::{Path, PathBuf};

use aviary_proto::jobs::{
    ApiError, CheckpointInfo, EpisodeInfo, EpisodeList, Job, JobList, JobSpec, JobState,
    MetricAnswer, MetricHistory, MetricNames,
};
use axum::Json;
use axum::body::{Body, Bytes};
use axum::extract::{Request, State};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use tower::ServiceExt;
use tower_http::services::ServeFile;
use utoipa::IntoParams;

use super::AppState;
use super::error::{Error, from_json_error};
use super::extract::{ApiPath, ApiQuery};
use crate::jobs::kinds;

type Answer<T> = Result<T, Error>;

fn new_id() -> String {
    let mut b = [0u8; 6];
    crate::token::random_bytes(&mut b);
    let t = crate::storage::now() as u64;
    format!(
        "job-{t:x}-{}",
        b.iter().map(|x| format!("{x:02x}")).collect::<String>()
    )
}

/// `POST /v1/jobs`: 201 with the new job; 200 with the existing one when `job_id` repeats
/// the same spec; 409 when it names a job with another spec.
#[utoipa::path(post, path = "/jobs", tag = "jobs", request_body = JobSpec,
    responses(
        (status = 201, description = "Queued", body = Job),
        (status = 200, description = "A job with this `job_id` and the same spec exists", body = Job),
        (status = 400, description = "Malformed JSON", body = ApiError),
        (status = 401, description = "Missing or wrong bearer token", body = ApiError),
        (status = 409, description = "`job_id` names a job with another spec", body = ApiError),
        (status = 413, description = "Body over the server's limit", body = ApiError),
        (status = 422, description = "A field is missing, unknown or out of range (named in `field`)", body = ApiError),
        (status = 429, description = "The queue is full", body = ApiError),
    ),
    security(("bearer" = [])))]
pub async fn submit(
    State(app): State<AppState>,
    body: Result<Bytes, axum::extract::rejection::BytesRejection>,
) -> Answer<Response> {
    let body = body.map_err(|e| {
        Error::new(
            e.status(),
            if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
                "body_too_large"
            } else {
                "bad_body"
            },
            e.body_text(),
        )
    })?;
    let mut value: serde_json::Value =
        serde_json::from_slice(&body).map_err(|e| from_json_error(&e))?;
    super::openapi::integral_floats_as_integers(&mut value);
    let spec = kinds::parse_spec(&value).map_err(Error::field)?;
    if spec.executor == aviary_proto::jobs::Executor::Ray && app.hub.ray.get().is_none() {
        return Err(Error::field(aviary_proto::FieldError::new(
            "executor",
            "this server has no Ray cluster (start it with `aviary serve --ray-address http://HOST:8265`)",
        )));
    }
    let id = spec.job_id.clone().unwrap_or_else(new_id);
    if let Some(existing) = app.hub.store.job(&id).map_err(Error::internal)? {
        return if existing.spec == spec {
            Ok((StatusCode::OK, Json(existing)).into_response())
        } else {
            Err(Error::new(
                StatusCode::CONFLICT,
                "conflict",
                format!("job {id:?} exists with another spec"),
            ))
        };
    }
    if let Some(start) = &spec.start_from {
        let job = app.hub.store.job(start).map_err(Error::internal)?;
        kinds::check_start(&spec, job.as_ref()).map_err(Error::field)?;
    }
    let queued = app
        .hub
        .store
        .count(JobState::Queued)
        .map_err(Error::internal)?;
    if queued >= app.max_queued {
        return Err(Error::new(
            StatusCode::TOO_MANY_REQUESTS,
            "queue_full",
            format!("{queued} jobs are queued (the limit); try again later"),
        ));
    }
    match app
        .hub
        .store
        .insert_job(&id, &spec)
        .map_err(Error::internal)?
    {
        Ok(job) => {
            app.hub.wake();
            Ok((StatusCode::CREATED, Json(job)).into_response())
        }
        Err(_) => Err(Error::new(
            StatusCode::CONFLICT,
            "conflict",
            format!("job {id:?} exists with another spec"),
        )),
    }
}

/// Query of `GET /v1/jobs`.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct ListQuery {
    /// Only jobs in this state.
    state: Option<JobState>,
    /// Skip this many (newest first).
    offset: Option<usize>,
    /// At most this many (default 100).
    #[param(minimum = 1, maximum = 1000)]
    limit: Option<usize>,
}

/// `GET /v1/jobs?state=&offset=&limit=` (newest first, limit 1..=1000, default 100).
#[utoipa::path(get, path = "/jobs", tag = "jobs",
    params(ListQuery),
    responses(
        (status = 200, description = "Jobs, newest first", body = JobList),
        (status = 400, description = "Bad query parameter (named in `field`)", body = ApiError),
        (status = 401, description = "Missing or wrong bearer token", body = ApiError),
    ),
    security(("bearer" = [])))]
pub async fn list(
    State(app): State<AppState>,
    ApiQuery(q): ApiQuery<ListQuery>,
) -> Answer<Json<JobList>> {
    let limit = q.limit.unwrap_or(100);
    if !(1..=1000).contains(&limit) {
        return Err(super::extract::bad_parameter(
            "limit",
            "must be between 1 and 1000",
        ));
    }
    let offset = q.offset.unwrap_or(0);
    let (jobs, total) = app
        .hub
        .store
        .list(q.state, offset, limit)
        .map_err(Error::internal)?;
    Ok(Json(JobList {
        jobs,
        total,
        offset,
    }))
}

/// The `{id}` of a job route.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Path)]
pub struct JobPath {
    /// Job id.
    pub id: String,
}

/// The `{id}` and `{name}` of a checkpoint route.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Path)]
pub struct CheckpointPath {
    /// Job id.
    pub id: String,
    /// Checkpoint name (from `GET /v1/jobs/{id}/checkpoints`).
    pub name: String,
}

/// The `{id}` and `{n}` of an episode route.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Path)]
pub struct EpisodePath {
    /// Job id.
    pub id: String,
    /// Episode number (from `GET /v1/jobs/{id}/episodes`).
    pub n: usize,
}

fn job(app: &AppState, id: &str) -> Answer<Job> {
    app.hub
        .store
        .job(id)
        .map_err(Error::internal)?
        .ok_or_else(|| Error::no_job(id))
}

/// `GET /v1/jobs/{id}`.
#[utoipa::path(get, path = "/jobs/{id}", tag = "jobs", params(JobPath),
    responses((status = 200, description = "The job", body = Job), (status = 401, description = "Missing or wrong bearer token", body = ApiError), (status = 404, description = "No such job", body = ApiError)),
    security(("bearer" = [])))]
pub async fn get_job(
    State(app): State<AppState>,
    ApiPath(JobPath { id }): ApiPath<JobPath>,
) -> Answer<Json<Job>> {
    Ok(Json(job(&app, &id)?))
}

/// `POST /v1/jobs/{id}/cancel`: a queued job is cancelled at once, a running one stops at
/// its next step (well within 2 s) after checkpointing.
#[utoipa::path(post, path = "/jobs/{id}/cancel", tag = "jobs", params(JobPath),
    responses((status = 200, description = "The job (cancelled, or stopping)", body = Job), (status = 401, description = "Missing or wrong bearer token", body = ApiError), (status = 404, description = "No such job", body = ApiError)),
    security(("bearer" = [])))]
pub async fn cancel(
    State(app): State<AppState>,
    ApiPath(JobPath { id }): ApiPath<JobPath>,
) -> Answer<Json<Job>> {
    job(&app, &id)?;
    app.hub
        .cancel(&id)
        .map(Json)
        .ok_or_else(|| Error::no_job(&id))
}

/// `DELETE /v1/jobs/{id}`: finished jobs only (409 otherwise); removes its files too.
#[utoipa::path(delete, path = "/jobs/{id}", tag = "jobs", params(JobPath),
    responses(
        (status = 204, description = "Deleted with its files"),
        (status = 401, description = "Missing or wrong bearer token", body = ApiError), (status = 404, description = "No such job", body = ApiError),
        (status = 409, description = "The job has not finished", body = ApiError),
    ),
    security(("bearer" = [])))]
pub async fn delete_job(
    State(app): State<AppState>,
    ApiPath(JobPath { id }): ApiPath<JobPath>,
) -> Answer<StatusCode> {
    let j = job(&app, &id)?;
    if !j.state.is_terminal() {
        return Err(Error::new(
            StatusCode::CONFLICT,
            "not_finished",
            format!("job {id:?} is {}; cancel it first", j.state.as_str()),
        ));
    }
    app.hub.store.delete(&id).map_err(Error::internal)?;
    let _ = std::fs::remove_dir_all(app.hub.job_dir(&id));
    app.flights.forget_job(&id);
    Ok(StatusCode::NO_CONTENT)
}

/// Query of the metrics route.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct MetricQuery {
    /// Metric name; without it, the names recorded so far.
    name: Option<String>,
}

/// `GET /v1/jobs/{id}/metrics?name=...`: the history of one metric; without `name`, the
/// names recorded so far.
#[utoipa::path(get, path = "/jobs/{id}/metrics", tag = "jobs",
    params(JobPath, MetricQuery),
    responses(
        (status = 200, description = "With `name`: its history; without: the names", body = MetricAnswer),
        (status = 401, description = "Missing or wrong bearer token", body = ApiError), (status = 404, description = "No such job", body = ApiError),
    ),
    security(("bearer" = [])))]
pub async fn metric(
    State(app): State<AppState>,
    ApiPath(JobPath { id }): ApiPath<JobPath>,
    ApiQuery(q): ApiQuery<MetricQuery>,
) -> Answer<Response> {
    job(&app, &id)?;
    match q.name {
        Some(name) => {
            let points = app.hub.store.metric(&id, &name).map_err(Error::internal)?;
            Ok(Json(MetricAnswer::History(MetricHistory { name, points })).into_response())
        }
        None => {
            let names: std::collections::BTreeSet<String> = app
                .hub
                .store
                .events_after(&id, 0)
                .map_err(Error::internal)?
                .into_iter()
                .filter(|e| e.data["type"] == "metric")
                .filter_map(|e| e.data["name"].as_str().map(str::to_string))
                .collect();
            Ok(Json(MetricAnswer::Names(MetricNames {
                names: names.into_iter().collect(),
            }))
            .into_response())
        }
    }
}

/// `GET /v1/jobs/{id}/logs`: the text log.
#[utoipa::path(get, path = "/jobs/{id}/logs", tag = "jobs", params(JobPath),
    responses((status = 200, description = "The text log", body = String, content_type = "text/plain"), (status = 401, description = "Missing or wrong bearer token", body = ApiError), (status = 404, description = "No such job", body = ApiError)),
    security(("bearer" = [])))]
pub async fn logs(
    State(app): State<AppState>,
    ApiPath(JobPath { id }): ApiPath<JobPath>,
) -> Answer<Response> {
    job(&app, &id)?;
    let lines = app.hub.store.log_lines(&id).map_err(Error::internal)?;
    Ok((
        [(
            axum::http::header::CONTENT_TYPE,
            "text/plain; charset=utf-8",
        )],
        lines.join("\n") + "\n",
    )
        .into_response())
}

/// The checkpoints of a job's run directory, named for their stage: a stage directory that
/// is a checkpoint (`segmenter`, `stage2`) by its name, the checkpoints inside one (step
/// checkpoints of `student` and `stage1`, SuReAL's `stage1` and `control`) as
/// `<stage>-<dir>` (`stage1-step-N`, `sureal-control`).
fn checkpoint_dirs(app: &AppState, id: &str) -> Vec<(String, PathBuf)> {
    let run = app.hub.job_dir(id).join("run");
    let mut stages: Vec<_> = std::fs::read_dir(&run)
        .map(|rd| rd.flatten().filter(|e| e.path().is_dir()).collect())
        .unwrap_or_default();
    stages.sort_by_key(|e| e.file_name());
    let mut out = Vec::new();
    for stage in stages {
        let name = stage.file_name().to_string_lossy().into_owned();
        let dir = stage.path();
        if is_checkpoint(&dir) {
            out.push((name, dir));
            continue;
        }
        let Ok(rd) = std::fs::read_dir(&dir) else {
            continue;
        };
        let mut v: Vec<_> = rd
            .flatten()
            .filter(|e| is_checkpoint(&e.path()))
            .map(|e| {
                (
                    format!("{name}-{}", e.file_name().to_string_lossy()),
                    e.path(),
                )
            })
            .collect();
        v.sort();
        out.extend(v);
    }
    out
}

/// Whether `dir` holds a checkpoint (its `config.json` is a checkpoint's, not, say, a
/// stage's marker).
fn is_checkpoint(dir: &Path) -> bool {
    std::fs::read_to_string(dir.join("config.json"))
        .ok()
        .and_then(|t| {
            serde_json::from_str::<aviary_learners::checkpoint::CheckpointConfig>(&t).ok()
        })
        .is_some()
}

fn info(name: &str, dir: &Path) -> Option<CheckpointInfo> {
    let cfg: aviary_learners::checkpoint::CheckpointConfig =
        serde_json::from_str(&std::fs::read_to_string(dir.join("config.json")).ok()?).ok()?;
    let created = std::fs::metadata(dir.join("config.json"))
        .and_then(|m| m.modified())
        .ok()
        .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
        .map_or(0.0, |d| d.as_secs_f64());
    let config_bytes = std::fs::metadata(dir.join("config.json")).map_or(0, |m| m.len());
    Some(CheckpointInfo {
        name: name.to_string(),
        step: cfg.step,
        size: cfg.files.iter().map(|f| f.bytes).sum::<u64>() + config_bytes,
        sha256: cfg
            .files
            .iter()
            .find(|f| f.name == "model.safetensors")
            .map(|f| f.sha256.clone())
            .unwrap_or_default(),
        created,
        files: std::iter::once("config.json".to_string())
            .chain(cfg.files.iter().map(|f| f.name.clone()))
            .collect(),
    })
}

/// `GET /v1/jobs/{id}/checkpoints`.
#[utoipa::path(get, path = "/jobs/{id}/checkpoints", tag = "jobs", params(JobPath),
    responses((status = 200, description = "Checkpoints", body = Vec<CheckpointInfo>), (status = 401, description = "Missing or wrong bearer token", body = ApiError), (status = 404, description = "No such job", body = ApiError)),
    security(("bearer" = [])))]
pub async fn checkpoints(
    State(app): State<AppState>,
    ApiPath(JobPath { id }): ApiPath<JobPath>,
) -> Answer<Json<Vec<CheckpointInfo>>> {
    job(&app, &id)?;
    Ok(Json(
        checkpoint_dirs(&app, &id)
            .iter()
            .filter_map(|(n, d)| info(n, d))
            .collect(),
    ))
}

/// Query of a checkpoint download.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct FileQuery {
    /// One of the checkpoint's files (default `model.safetensors`).
    file: Option<String>,
}

async fn serve_file(path: PathBuf, req: Request) -> Answer<Response> {
    let r = ServeFile::new(path)
        .oneshot(req)
        .await
        .map_err(Error::internal)?;
    Ok(r.map(Body::new))
}

/// `GET /v1/jobs/{id}/checkpoints/{name}?file=model.safetensors|config.json|...` (default
/// `model.safetensors`; byte ranges supported).
#[utoipa::path(get, path = "/jobs/{id}/checkpoints/{name}", tag = "jobs",
    params(CheckpointPath, FileQuery),
    responses(
        (status = 200, description = "The file: weights, optimizer state (binary) or the JSON config",
            content((Vec<u8> = "application/octet-stream"), (Object = "application/json"))),
        (status = 206, description = "A byte range of it (`Range` header)",
            content((Vec<u8> = "application/octet-stream"), (String = "application/json"))),
        (status = 401, description = "Missing or wrong bearer token", body = ApiError),
        (status = 404, description = "No such job, checkpoint or file", body = ApiError),
        (status = 416, description = "Unsatisfiable range"),
    ),
    security(("bearer" = [])))]
pub async fn checkpoint_file(
    State(app): State<AppState>,
    ApiPath(CheckpointPath { id, name }): ApiPath<CheckpointPath>,
    ApiQuery(q): ApiQuery<FileQuery>,
    req: Request,
) -> Answer<Response> {
    job(&app, &id)?;
    let dirs = checkpoint_dirs(&app, &id);
    let (_, dir) = dirs.iter().find(|(n, _)| *n == name).ok_or_else(|| {
        Error::new(
            StatusCode::NOT_FOUND,
            "not_found",
            format!("job {id:?} has no checkpoint {name:?}"),
        )
    })?;
    let file = q.file.unwrap_or_else(|| "model.safetensors".into());
    let listed = info(&name, dir).is_some_and(|i| i.files.contains(&file));
    if !listed {
        return Err(Error {
            status: StatusCode::NOT_FOUND,
            body: aviary_proto::jobs::ApiError {
                error: "not_found".into(),
                field: Some("file".into()),
                message: format!("checkpoint {name:?} has no file {file:?}"),
            },
        });
    }
    serve_file(dir.join(file), req).await
}

fn episode_files(app: &AppState, id: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(app.hub.job_dir(id).join("episodes"))
        .map(|rd| {
            rd.flatten()
                .map(|e| e.path())
                .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

/// `GET /v1/jobs/{id}/episodes`: the logged episodes.
#[utoipa::path(get, path = "/jobs/{id}/episodes", tag = "jobs", params(JobPath),
    responses((status = 200, description = "Logged episodes", body = EpisodeList), (status = 401, description = "Missing or wrong bearer token", body = ApiError), (status = 404, description = "No such job", body = ApiError)),
    security(("bearer" = [])))]
pub async fn episodes(
    State(app): State<AppState>,
    ApiPath(JobPath { id }): ApiPath<JobPath>,
) -> Answer<Json<EpisodeList>> {
    job(&app, &id)?;
    let episodes = episode_files(&app, &id)
        .iter()
        .enumerate()
        .map(|(n, p)| EpisodeInfo {
            n,
            file: p
                .file_name()
                .map(|f| f.to_string_lossy().into_owned())
                .unwrap_or_default(),
            bytes: std::fs::metadata(p).map_or(0, |m| m.len()),
        })
        .collect();
    Ok(Json(EpisodeList { episodes }))
}

/// `GET /v1/jobs/{id}/episodes/{n}`: one episode log.
#[utoipa::path(get, path = "/jobs/{id}/episodes/{n}", tag = "jobs",
    params(EpisodePath),
    responses(
        (status = 200, description = "The episode log (MCAP)", body = Vec<u8>, content_type = "application/octet-stream"),
        (status = 206, description = "A byte range of it", body = Vec<u8>, content_type = "application/octet-stream"),
        (status = 401, description = "Missing or wrong bearer token", body = ApiError),
        (status = 404, description = "No such job or episode", body = ApiError),
        (status = 416, description = "Unsatisfiable range"),
    ),
    security(("bearer" = [])))]
pub async fn episode_file(
    State(app): State<AppState>,
    ApiPath(EpisodePath { id, n }): ApiPath<EpisodePath>,
    req: Request,
) -> Answer<Response> {
    job(&app, &id)?;
    let files = episode_files(&app, &id);
    let p = files.get(n).ok_or_else(|| {
        Error::new(
            StatusCode::NOT_FOUND,
            "not_found",
            format!("job {id:?} has no episode {n}"),
        )
    })?;
    serve_file(p.clone(), req).await
}
