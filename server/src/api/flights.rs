//! Live flights (`/v1/flights`) and the layouts they fly in (`/v1/layouts`): see
//! [`crate::flights`]. A flight's event stream replays its events from the start (or after
//! `Last-Event-ID`), follows it live and ends after the summary; when the last open stream
//! of a running flight closes, the flight stops.

use std::convert::Infallible;
use std::sync::Arc;
use std::time::Duration;

use aviary_proto::flights::{Flight, FlightRequest, Layout};
use aviary_proto::jobs::ApiError;
use aviary_proto::world::WorldKind;
use axum::Json;
use axum::body::{Body, Bytes};
use axum::extract::{Request, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use futures_util::Stream;
use serde::Deserialize;
use tower::ServiceExt;
use tower_http::services::ServeFile;
use utoipa::{IntoParams, ToSchema};

use super::AppState;
use super::error::Error;
use super::extract::{ApiPath, ApiQuery, bad_parameter};
use crate::flights::{LiveFlight, StartError, WatchGuard, request, runner};

type Answer<T> = Result<T, Error>;

/// Seconds a client is told to wait when every flight slot is taken.
const RETRY_AFTER_S: u32 = 5;

/// Path of one flight.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Path)]
pub struct FlightPath {
    /// Flight id.
    id: String,
}

fn no_flight(id: &str) -> Error {
    Error::new(
        StatusCode::NOT_FOUND,
        "not_found",
        format!("no flight {id:?}"),
    )
}

fn now_ms() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64)
}

/// Parses a flight request, naming the field a problem is in (`speed`, `start.yaw`, an
/// unknown `start.z`).
fn parse_request(body: &[u8]) -> Answer<FlightRequest> {
    let mut value: serde_json::Value =
        serde_json::from_slice(body).map_err(|e| super::error::from_json_error(&e))?;
    super::openapi::integral_floats_as_integers(&mut value);
    serde_path_to_error::deserialize(value).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        let mut err = super::error::from_json_error(&inner);
        // The path ends at the offending field, an unknown one included.
        if path != "." {
            err.body.field = Some(path);
        }
        err
    })
}

/// `POST /v1/flights`: starts a flight.
#[utoipa::path(post, path = "/flights", tag = "flights", request_body = FlightRequest,
    responses(
        (status = 201, description = "The flight, flying (its events at `/v1/flights/{id}/events`)", body = Flight),
        (status = 400, description = "Malformed JSON", body = ApiError),
        (status = 401, description = "Missing or wrong bearer token", body = ApiError),
        (status = 413, description = "Body over the server's limit", body = ApiError),
        (status = 422, description = "A field is missing, unknown or out of range, the job is not a finished PVN2 or orchard job, the checkpoint is not one of its Stage 1 checkpoints, the start is outside the arena or inside a landmark, an orchard job's request names PVN2's fields (or a PVN2 job's names `scenario` or `seed`) (named in `field`)", body = ApiError),
        (status = 429, description = "The server flies its most flights at once (`Retry-After` says when to retry)", body = ApiError,
            headers(("Retry-After" = u32, description = "Seconds to wait"))),
    ),
    security(("bearer" = [])))]
pub async fn start(
    State(app): State<AppState>,
    body: Result<Bytes, axum::extract::rejection::BytesRejection>,
) -> Answer<Response> {
    let body = body.map_err(|e| Error::new(e.status(), "bad_body", e.body_text()))?;
    let req = parse_request(&body)?;
    let hub = app.hub.clone();
    let checked = tokio::task::spawn_blocking(move || request::check(&hub, &req, now_ms()))
        .await
        .map_err(Error::internal)?
        .map_err(Error::field)?;
    let flight = match app.flights.admit(checked.meta.clone()) {
        Ok(f) => f,
        Err(e @ StartError::Busy { .. }) => {
            let mut r = Error::new(
                StatusCode::TOO_MANY_REQUESTS,
                "too_many_flights",
                e.to_string(),
            )
            .into_response();
            r.headers_mut()
                .insert(header::RETRY_AFTER, HeaderValue::from(RETRY_AFTER_S));
            return Ok(r);
        }
    };
    let meta = flight.flight();
    runner::spawn(app.hub.clone(), app.flights.clone(), flight, checked);
    Ok((StatusCode::CREATED, Json(meta)).into_response())
}

/// `GET /v1/flights`: the flights in memory (running and recent), newest first.
#[utoipa::path(get, path = "/flights", tag = "flights",
    responses((status = 200, description = "Flights", body = Vec<Flight>),
        (status = 401, description = "Missing or wrong bearer token", body = ApiError)),
    security(("bearer" = [])))]
pub async fn list(State(app): State<AppState>) -> Json<Vec<Flight>> {
    Json(app.flights.list())
}

/// `GET /v1/flights/{id}`: a flight's state and, once it ended, its summary.
#[utoipa::path(get, path = "/flights/{id}", tag = "flights", params(FlightPath),
    responses((status = 200, description = "The flight", body = Flight),
        (status = 401, description = "Missing or wrong bearer token", body = ApiError),
        (status = 404, description = "No such flight", body = ApiError)),
    security(("bearer" = [])))]
pub async fn get_flight(
    State(app): State<AppState>,
    ApiPath(FlightPath { id }): ApiPath<FlightPath>,
) -> Answer<Json<Flight>> {
    app.flights.get(&id).map(Json).ok_or_else(|| no_flight(&id))
}

/// `DELETE /v1/flights/{id}`: stops a running flight (it ends `cancelled` at its next
/// decision, with a summary and a log); a flight that has ended is answered as it is.
#[utoipa::path(delete, path = "/flights/{id}", tag = "flights", params(FlightPath),
    responses((status = 200, description = "The flight (still `running` until it stops at its next decision)", body = Flight),
        (status = 401, description = "Missing or wrong bearer token", body = ApiError),
        (status = 404, description = "No such flight", body = ApiError)),
    security(("bearer" = [])))]
pub async fn stop(
    State(app): State<AppState>,
    ApiPath(FlightPath { id }): ApiPath<FlightPath>,
) -> Answer<Json<Flight>> {
    if let Some(f) = app.flights.live(&id) {
        f.cancel();
        return Ok(Json(f.flight()));
    }
    app.flights.get(&id).map(Json).ok_or_else(|| no_flight(&id))
}

/// `GET /v1/flights/{id}/log`: the flight's MCAP log (the channels of a job's episode log,
/// with `/pvn/visitation` and `/pvn/goal`), once it has ended.
#[utoipa::path(get, path = "/flights/{id}/log", tag = "flights", params(FlightPath),
    responses(
        (status = 200, description = "The flight's log (MCAP)", body = Vec<u8>, content_type = "application/octet-stream"),
        (status = 206, description = "A byte range of it", body = Vec<u8>, content_type = "application/octet-stream"),
        (status = 401, description = "Missing or wrong bearer token", body = ApiError),
        (status = 404, description = "No such flight", body = ApiError),
        (status = 409, description = "The flight is still flying, or failed before it had a log", body = ApiError),
        (status = 416, description = "Unsatisfiable range"),
    ),
    security(("bearer" = [])))]
pub async fn log(
    State(app): State<AppState>,
    ApiPath(FlightPath { id }): ApiPath<FlightPath>,
    req: Request,
) -> Answer<Response> {
    let flight = app.flights.get(&id).ok_or_else(|| no_flight(&id))?;
    let path = app.flights.log_path(&id);
    if !flight.state.is_terminal() || !path.is_file() {
        return Err(Error::new(
            StatusCode::CONFLICT,
            "no_log_yet",
            format!(
                "flight {id:?} is {}: its log is written when it ends",
                serde_json::to_value(flight.state)
                    .ok()
                    .and_then(|v| v.as_str().map(str::to_owned))
                    .unwrap_or_default()
            ),
        ));
    }
    let r = ServeFile::new(path)
        .oneshot(req)
        .await
        .map_err(Error::internal)?;
    Ok(r.map(Body::new))
}

struct Cursor {
    flight: Arc<LiveFlight>,
    rx: tokio::sync::watch::Receiver<usize>,
    next: usize,
    _guard: WatchGuard,
}

/// `GET /v1/flights/{id}/events`: Server-Sent Events, one per decision, then the summary.
#[utoipa::path(get, path = "/flights/{id}/events", tag = "flights",
    params(FlightPath,
        ("Last-Event-ID" = Option<u64>, Header, description = "Resume after this event id")),
    responses(
        (status = 200, description = "Server-Sent Events, each `data` a `FlightEvent` as JSON (`decision`s in order, then `summary` or `error`), each `id` its number from 0; the stream ends after the last. Closing the last open stream of a running flight stops it.",
            body = String, content_type = "text/event-stream"),
        (status = 400, description = "`Last-Event-ID` is not an event id", body = ApiError),
        (status = 401, description = "Missing or wrong bearer token", body = ApiError),
        (status = 404, description = "No such flight in memory", body = ApiError),
    ),
    security(("bearer" = [])))]
pub async fn events(
    State(app): State<AppState>,
    ApiPath(FlightPath { id }): ApiPath<FlightPath>,
    headers: HeaderMap,
) -> Answer<Sse<impl Stream<Item = Result<Event, Infallible>>>> {
    let flight = app.flights.live(&id).ok_or_else(|| no_flight(&id))?;
    let next = match headers.get("last-event-id") {
        None => 0,
        Some(v) => v
            .to_str()
            .ok()
            .and_then(|v| v.trim().parse::<usize>().ok())
            .map(|n| n + 1)
            .ok_or_else(|| {
                bad_parameter(
                    "Last-Event-ID",
                    "must be an event id (a non-negative integer) from an earlier stream",
                )
            })?,
    };
    let cursor = Cursor {
        rx: flight.subscribe(),
        _guard: flight.watch(),
        flight,
        next,
    };
    let s = futures_util::stream::unfold(cursor, |mut c| async move {
        loop {
            if let Some(json) = c.flight.events_from(c.next).into_iter().next() {
                let e = Event::default().id(c.next.to_string()).data(&*json);
                c.next += 1;
                return Some((Ok(e), c));
            }
            if c.flight.events_ended() && c.next >= c.flight.event_count() {
                return None;
            }
            // Woken by the next event; a dropped sender (never, while the flight is held)
            // ends the stream.
            if c.rx.changed().await.is_err() {
                return None;
            }
        }
    });
    // Frequent keep-alives find a closed connection quickly even between slow decisions.
    Ok(Sse::new(s).keep_alive(KeepAlive::new().interval(Duration::from_millis(500))))
}

/// The worlds with layouts: the arenas.
#[derive(Debug, Clone, Copy, Deserialize, ToSchema)]
#[serde(rename_all = "kebab-case")]
pub enum ArenaWorld {
    /// The small cage arena.
    ArenaCage,
    /// The large arena.
    ArenaLarge,
}

/// Query of `GET /v1/layouts`.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct LayoutQuery {
    /// `arena-cage` (default) or `arena-large`.
    #[param(inline)]
    world: Option<ArenaWorld>,
    /// The layout's seed (default 0).
    seed: Option<u64>,
}

/// `GET /v1/layouts?world=&seed=`: a generated layout's landmarks, generated instruction and
/// top-down map.
#[utoipa::path(get, path = "/layouts", tag = "flights", params(LayoutQuery),
    responses((status = 200, description = "The layout", body = Layout),
        (status = 400, description = "`world` is not `arena-cage` or `arena-large`, or `seed` is not a non-negative integer", body = ApiError),
        (status = 401, description = "Missing or wrong bearer token", body = ApiError)),
    security(("bearer" = [])))]
pub async fn layout(
    State(app): State<AppState>,
    ApiQuery(q): ApiQuery<LayoutQuery>,
) -> Answer<Json<Layout>> {
    let world = match q.world {
        None | Some(ArenaWorld::ArenaCage) => WorldKind::ArenaCage,
        Some(ArenaWorld::ArenaLarge) => WorldKind::ArenaLarge,
    };
    let flights = app.flights.clone();
    let seed = q.seed.unwrap_or(0);
    let layout =
        tokio::task::spawn_blocking(move || crate::flights::layouts::layout(&flights, world, seed))
            .await
            .map_err(Error::internal)?
            .map_err(Error::internal)?;
    Ok(Json(layout))
}
