//! The HTTP API (axum). Every `/v1` route needs `Authorization: Bearer <token>`; `/healthz`
//! and `/metrics` (Prometheus text) are open. Errors are JSON ([`error::Error`]).

pub mod error;
pub mod events;
pub mod extract;
pub mod flights;
pub mod jobs;
pub mod objects;
pub mod openapi;
pub mod remote;
pub mod web;

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use axum::Router;
use axum::extract::{DefaultBodyLimit, Request, State};
use axum::http::{StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};

use crate::jobs::Hub;

/// Server-wide state of the handlers.
pub struct App {
    /// Jobs, events, store.
    pub hub: Arc<Hub>,
    /// Live flights.
    pub flights: Arc<crate::flights::Flights>,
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
    /// The OpenAPI document, serialised once.
    pub openapi: String,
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

/// `GET /healthz`: liveness, no token needed.
#[utoipa::path(get, path = "/healthz", tag = "server",
    responses((status = 200, description = "The server is up", body = String, content_type = "text/plain")))]
async fn healthz() -> &'static str {
    "ok\n"
}

/// `GET /metrics`: Prometheus text exposition, no token needed.
#[utoipa::path(get, path = "/metrics", tag = "server",
    responses((status = 200, description = "Prometheus metrics (jobs by state, episodes, frames, train samples, HTTP latency)",
        body = String, content_type = "text/plain")))]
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

/// The OpenAPI document's fixed parts; the paths come from the handlers' annotations.
#[derive(utoipa::OpenApi)]
#[openapi(
    info(
        title = "aviary",
        description = "Training jobs, live events, episode logs and checkpoints of an aviary server. Every `/v1` route needs `Authorization: Bearer <token>`."
    ),
    modifiers(&BearerAuth),
    tags((name = "jobs", description = "Training and rollout jobs"), (name = "flights", description = "Live flights: a trained PVN2 flying one typed or generated instruction while clients watch its decisions, and the layouts it flies in"), (name = "objects", description = "The few-shot object database: objects grounding can recognise, each a few image crops and phrases"), (name = "remote", description = "What the driver of a job running on a Ray cluster reports back through (events, checkpoint files, episodes)"), (name = "server", description = "Health, metrics, this document"), (name = "web", description = "The browser UI"))
)]
struct ApiDoc;

struct BearerAuth;

impl utoipa::Modify for BearerAuth {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};
        let components = openapi.components.get_or_insert_with(Default::default);
        components.add_security_scheme(
            "bearer",
            SecurityScheme::Http(HttpBuilder::new().scheme(HttpAuthScheme::Bearer).build()),
        );
    }
}

/// `GET /openapi.json`: this server's OpenAPI document.
#[utoipa::path(get, path = "/openapi.json", tag = "server",
    responses((status = 200, description = "The OpenAPI document", body = Object)))]
async fn openapi_json(State(app): State<AppState>) -> Response {
    (
        [(header::CONTENT_TYPE, "application/json")],
        app.openapi.clone(),
    )
        .into_response()
}

/// The routes and their OpenAPI document, from the same handler annotations (so the document
/// cannot miss a route).
pub fn routes() -> (Router<AppState>, utoipa::openapi::OpenApi, Router<AppState>) {
    use utoipa::OpenApi;
    use utoipa_axum::router::OpenApiRouter;
    use utoipa_axum::routes;
    let (v1, v1_doc) = OpenApiRouter::<AppState>::new()
        .routes(routes!(jobs::submit, jobs::list))
        .routes(routes!(jobs::get_job, jobs::delete_job))
        .routes(routes!(jobs::cancel))
        .routes(routes!(events::stream))
        .routes(routes!(jobs::metric))
        .routes(routes!(jobs::logs))
        .routes(routes!(jobs::checkpoints))
        .routes(routes!(jobs::checkpoint_file))
        .routes(routes!(jobs::episodes))
        .routes(routes!(jobs::episode_file))
        .routes(routes!(remote::task))
        .routes(routes!(remote::events))
        .routes(routes!(remote::episode))
        .merge(
            // Checkpoint files of remote runs are larger than any JSON body.
            OpenApiRouter::new()
                .routes(routes!(remote::file))
                .layer(DefaultBodyLimit::max(remote::FILE_LIMIT)),
        )
        .merge(
            // Uploads of photos need more than a job spec's limit; this inner limit wins.
            OpenApiRouter::new()
                .routes(routes!(objects::list, objects::add))
                .layer(DefaultBodyLimit::max(objects::UPLOAD_LIMIT)),
        )
        .routes(routes!(objects::get_object, objects::delete_object))
        .routes(routes!(objects::image))
        .routes(routes!(flights::start, flights::list))
        .routes(routes!(flights::get_flight, flights::stop))
        .routes(routes!(flights::events))
        .routes(routes!(flights::log))
        .routes(routes!(flights::layout))
        .split_for_parts();
    let (open, mut doc) = OpenApiRouter::<AppState>::with_openapi(ApiDoc::openapi())
        .routes(routes!(healthz))
        .routes(routes!(metrics))
        .routes(routes!(openapi_json))
        .routes(routes!(web::index))
        .routes(routes!(web::asset))
        .split_for_parts();
    let mut nested = utoipa::openapi::OpenApi::default();
    nested.paths = v1_doc.paths;
    nested.components = v1_doc.components;
    doc = doc.nest("/v1", nested);
    (v1, doc, open)
}

/// The finished OpenAPI document (see [`openapi`]), as served at `/openapi.json`.
pub fn document() -> serde_json::Value {
    openapi::finish(routes().1)
}

/// The router: `/v1` behind the token, a body size limit of `body_limit` bytes.
pub fn router(app: AppState, body_limit: usize) -> Router {
    let (v1, _, open) = routes();
    let v1 = v1.route_layer(middleware::from_fn_with_state(app.clone(), auth));
    Router::new()
        .nest("/v1", v1)
        .merge(open)
        .layer(DefaultBodyLimit::max(body_limit))
        .layer(middleware::from_fn_with_state(app.clone(), timing))
        .fallback(|| async {
            error::Error::new(StatusCode::NOT_FOUND, "not_found", "no such route")
        })
        .with_state(app)
}
