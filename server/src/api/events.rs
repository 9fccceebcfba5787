//! `GET /v1/jobs/{id}/events`: Server-Sent Events. Stored events after `Last-Event-ID` are
//! replayed from the database, then live ones follow; each `data:` is a JSON object with a
//! `"type"` (`state` events carry `"state"`), each `id:` its sequence number. The stream
//! ends after the job's terminal state event.

use std::collections::VecDeque;
use std::convert::Infallible;
use std::sync::Arc;

use axum::extract::State;
use axum::http::HeaderMap;
use axum::response::sse::{Event, KeepAlive, Sse};
use futures_util::Stream;
use tokio::sync::broadcast::{Receiver, error::RecvError};

use super::AppState;
use super::error::Error;
use crate::jobs::Hub;
use crate::jobs::hub::LiveEvent;
use crate::storage::StoredEvent;

fn terminal(data: &serde_json::Value) -> bool {
    data["type"] == "state"
        && data["state"]
            .as_str()
            .and_then(aviary_proto::jobs::JobState::parse)
            .is_some_and(|s| s.is_terminal())
}

struct Cursor {
    hub: Arc<Hub>,
    id: String,
    rx: Receiver<LiveEvent>,
    backlog: VecDeque<StoredEvent>,
    last: u64,
    done: bool,
}

/// The SSE route.
#[utoipa::path(get, path = "/jobs/{id}/events", tag = "jobs",
    params(super::jobs::JobPath,
        ("Last-Event-ID" = Option<u64>, Header, description = "Resume after this event id")),
    responses(
        (status = 200, description = "Server-Sent Events, each a `ServerSentEvent` whose `data` is a `JobEvent` as JSON; the stream ends after the job's terminal state",
            body = String, content_type = "text/event-stream"),
        (status = 400, description = "`Last-Event-ID` is not an event id", body = aviary_proto::jobs::ApiError),
        (status = 401, description = "Missing or wrong bearer token", body = aviary_proto::jobs::ApiError),
        (status = 404, description = "No such job", body = aviary_proto::jobs::ApiError),
    ),
    security(("bearer" = [])))]
pub async fn stream(
    State(app): State<AppState>,
    super::extract::ApiPath(super::jobs::JobPath { id }): super::extract::ApiPath<
        super::jobs::JobPath,
    >,
    headers: HeaderMap,
) -> Result<Sse<impl Stream<Item = Result<Event, Infallible>>>, Error> {
    let job = app
        .hub
        .store
        .job(&id)
        .map_err(Error::internal)?
        .ok_or_else(|| Error::no_job(&id))?;
    let after = match headers.get("last-event-id") {
        None => 0,
        Some(v) => v
            .to_str()
            .ok()
            .and_then(|v| v.trim().parse::<u64>().ok())
            .ok_or_else(|| {
                super::extract::bad_parameter(
                    "Last-Event-ID",
                    "must be an event id (a non-negative integer) from an earlier stream",
                )
            })?,
    };
    // Subscribe before reading the backlog so nothing falls between the two.
    let rx = app.hub.events.subscribe();
    let backlog: VecDeque<StoredEvent> = app
        .hub
        .store
        .events_after(&id, after)
        .map_err(Error::internal)?
        .into();
    let done = backlog.is_empty() && job.state.is_terminal();
    let cursor = Cursor {
        hub: app.hub.clone(),
        id,
        rx,
        backlog,
        last: after,
        done,
    };
    let s = futures_util::stream::unfold(cursor, |mut c| async move {
        if c.done {
            return None;
        }
        loop {
            if let Some(ev) = c.backlog.pop_front() {
                if ev.seq <= c.last {
                    continue;
                }
                c.last = ev.seq;
                c.done = terminal(&ev.data);
                let e = Event::default()
                    .id(ev.seq.to_string())
                    .data(ev.data.to_string());
                return Some((Ok(e), c));
            }
            match c.rx.recv().await {
                Ok(le) if le.job == c.id && le.seq > c.last => c.backlog.push_back(StoredEvent {
                    seq: le.seq,
                    data: le.data,
                }),
                Ok(_) => {}
                // Fell behind the channel: catch up from the database, which has everything.
                Err(RecvError::Lagged(_)) => match c.hub.store.events_after(&c.id, c.last) {
                    Ok(v) => c.backlog.extend(v),
                    Err(_) => return None,
                },
                Err(RecvError::Closed) => return None,
            }
        }
    });
    Ok(Sse::new(s).keep_alive(KeepAlive::default()))
}
