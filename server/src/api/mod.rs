//! The HTTP API (axum). Every `/v1` route needs `Authorization: Bearer <token>`; `/healthz`
//! and `/metrics` (Prometheus text) are open. Errors are JSON ([`error::Error`]).

pub mod error;
pub mod events;
pub mod jobs;

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use axum::Router;
use axum::extract::{DefaultBodyLimit, Request, State};
use axum::http::{StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};

use crate::jobs::Hub;

/// Server-wide state of the handlers.
pub struct App {
    /// Jobs, events, store.
    pub hub: Arc<Hub>,
    /// The bearer token.
    pub token: String,
    /// Most jobs that may wait in the queue.
    pub max_queued: usize,
    /// Jobs running now (from the scheduler).
    pub running: Arc<AtomicU64>,
    /// HTTP requests answered.
    pub requests: AtomicU64,
    /// Sum of their latencies, microseconds.
    pub latency_us: AtomicU64,
    /// Latency histogram: counts at or below 1, 5, 20, 100, 1000 ms and above.
    pub latency_buckets: [AtomicU64; 6],
}

/// Upper edges of the latency buckets, seconds.
const BUCKETS_S: [f64; 5] = [0.001, 0.005, 0.02, 0.1, 1.0];

/// Shared handler state.
pub type AppState = Arc<App>;

async fn auth(State(app): State<AppState>, req: Request, next: Next) -> Response {
    let ok = req
        .headers()
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "))
        .is_some_and(|t| constant_time_eq(t.as_bytes(), app.token.as_bytes()));
    if ok {
        next.run(req).await
    } else {
        let missing = req.headers().get(header::AUTHORIZATION).is_none();
        let mut r = error::Error::new(
            StatusCode::UNAUTHORIZED,
            "unauthorized",
            if missing {
                "missing bearer token (Authorization: Bearer <token>)"
            } else {
                "wrong bearer token"
            },
        )
        .into_response();
        r.headers_mut().insert(
            header::WWW_AUTHENTICATE,
            header::HeaderValue::from_static("Bearer"),
        );
        r
    }
}

fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

async fn timing(State(app): State<AppState>, req: Request, next: Next) -> Response {
    let t0 = Instant::now();
    let r = next.run(req).await;
    let dt = t0.elapsed();
    app.requests.fetch_add(1, Ordering::Relaxed);
    app.latency_us
        .fetch_add(dt.as_micros() as u64, Ordering::Relaxed);
    let s = dt.as_secs_f64();
    let b = BUCKETS_S
        .iter()
        .position(|&e| s <= e)
        .unwrap_or(BUCKETS_S.len());
    app.latency_buckets[b].fetch_add(1, Ordering::Relaxed);
    r
}

async fn healthz() -> &'static str {
    "ok\n"
}

async fn metrics(State(app): State<AppState>) -> Response {
    use aviary_proto::jobs::JobState;
    let mut s = String::from("# HELP aviary_jobs Jobs by state.\n# TYPE aviary_jobs gauge\n");
    for st in [
        JobState::Queued,
        JobState::Running,
        JobState::Succeeded,
        JobState::Failed,
        JobState::Cancelled,
    ] {
        let n = app.hub.store.count(st).unwrap_or(0);
        s.push_str(&format!("aviary_jobs{{state=\"{}\"}} {n}\n", st.as_str()));
    }
    s.push_str(&format!(
        "# HELP aviary_episodes_total Episodes flown by jobs.\n# TYPE aviary_episodes_total counter\naviary_episodes_total {}\n",
        app.hub.episodes.load(Ordering::Relaxed)
    ));
    s.push_str(&format!(
        "# HELP aviary_train_samples_total Training samples processed.\n# TYPE aviary_train_samples_total counter\naviary_train_samples_total {}\n",
        app.hub.train_samples.load(Ordering::Relaxed)
    ));
    s.push_str("# HELP aviary_http_request_duration_seconds HTTP latency.\n# TYPE aviary_http_request_duration_seconds histogram\n");
    let mut cum = 0;
    for (i, e) in BUCKETS_S.iter().enumerate() {
        cum += app.latency_buckets[i].load(Ordering::Relaxed);
        s.push_str(&format!(
            "aviary_http_request_duration_seconds_bucket{{le=\"{e}\"}} {cum}\n"
        ));
    }
    cum += app.latency_buckets[BUCKETS_S.len()].load(Ordering::Relaxed);
    s.push_str(&format!(
        "aviary_http_request_duration_seconds_bucket{{le=\"+Inf\"}} {cum}\naviary_http_request_duration_seconds_sum {}\naviary_http_request_duration_seconds_count {}\n",
        app.latency_us.load(Ordering::Relaxed) as f64 / 1e6,
        app.requests.load(Ordering::Relaxed)
    ));
    ([(header::CONTENT_TYPE, "text/plain; version=0.0.4")], s).into_response()
}

/// The router: `/v1` behind the token, a body size limit of `body_limit` bytes.
pub fn router(app: AppState, body_limit: usize) -> Router {
    let v1 = Router::new()
        .route("/jobs", post(jobs::submit).get(jobs::list))
        .route("/jobs/{id}", get(jobs::get_job).delete(jobs::delete_job))
        .route("/jobs/{id}/cancel", post(jobs::cancel))
        .route("/jobs/{id}/events", get(events::stream))
        .route("/jobs/{id}/metrics", get(jobs::metric))
        .route("/jobs/{id}/logs", get(jobs::logs))
        .route("/jobs/{id}/checkpoints", get(jobs::checkpoints))
        .route("/jobs/{id}/checkpoints/{name}", get(jobs::checkpoint_file))
        .route("/jobs/{id}/episodes", get(jobs::episodes))
        .route("/jobs/{id}/episodes/{n}", get(jobs::episode_file))
        .route_layer(middleware::from_fn_with_state(app.clone(), auth));
    Router::new()
        .nest("/v1", v1)
        .route("/healthz", get(healthz))
        .route("/metrics", get(metrics))
        .layer(DefaultBodyLimit::max(body_limit))
        .layer(middleware::from_fn_with_state(app.clone(), timing))
        .fallback(|| async {
            error::Error::new(StatusCode::NOT_FOUND, "not_found", "no such route")
        })
        .with_state(app)
}
