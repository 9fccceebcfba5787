//! The web UI (`web-client/`), built into the binary: `/` is the page, `/ui/{file}` its
//! scripts, style and job presets. Nothing is fetched from the network at run time.

use axum::extract::Path;
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};

use super::error::Error;

/// The UI's files: name, content type, bytes.
const FILES: &[(&str, &str, &str)] = &[
    (
        "app.js",
        "text/javascript; charset=utf-8",
        include_str!("../../../web-client/app.js"),
    ),
    (
        "chart.js",
        "text/javascript; charset=utf-8",
        include_str!("../../../web-client/chart.js"),
    ),
    (
        "mcap.js",
        "text/javascript; charset=utf-8",
        include_str!("../../../web-client/mcap.js"),
    ),
    (
        "style.css",
        "text/css; charset=utf-8",
        include_str!("../../../web-client/style.css"),
    ),
];

const INDEX: &str = include_str!("../../../web-client/index.html");

/// The documented job specs of `examples/jobs/`, offered as presets on the submit page.
const PRESETS: &[(&str, &str)] = &[
    ("smoke", include_str!("../../../examples/jobs/smoke.json")),
    (
        "orchard-imitation",
        include_str!("../../../examples/jobs/orchard-imitation.json"),
    ),
    (
        "orchard-dagger",
        include_str!("../../../examples/jobs/orchard-dagger.json"),
    ),
    (
        "rollout",
        include_str!("../../../examples/jobs/rollout.json"),
    ),
];

fn presets_json() -> String {
    let mut m = serde_json::Map::new();
    for (name, text) in PRESETS {
        // The presets are this repository's own files (checked by a test); one that does not
        // parse is shown as a string rather than failing the page.
        let v = serde_json::from_str(text).unwrap_or_else(|_| serde_json::Value::from(*text));
        m.insert((*name).to_string(), v);
    }
    serde_json::Value::Object(m).to_string()
}

/// `GET /`: the web UI.
#[utoipa::path(get, path = "/", tag = "web",
    responses((status = 200, description = "The web UI's page", body = String, content_type = "text/html")))]
pub async fn index() -> Response {
    (
        [
            (header::CONTENT_TYPE, "text/html; charset=utf-8"),
            (header::CACHE_CONTROL, "no-cache"),
        ],
        INDEX,
    )
        .into_response()
}

/// `GET /ui/{file}`: the UI's scripts, style sheet and `presets.json`.
#[utoipa::path(get, path = "/ui/{file}", tag = "web",
    params(("file" = String, Path, description = "app.js, chart.js, mcap.js, style.css or presets.json")),
    responses(
        (status = 200, description = "The file", content(
            (String = "text/javascript"), (String = "text/css"), (Object = "application/json"))),
        (status = 404, description = "No such file", body = aviary_proto::jobs::ApiError),
    ))]
pub async fn asset(Path(file): Path<String>) -> Result<Response, Error> {
    if file == "presets.json" {
        return Ok(([(header::CONTENT_TYPE, "application/json")], presets_json()).into_response());
    }
    let (_, ctype, body) = FILES.iter().find(|(n, _, _)| *n == file).ok_or_else(|| {
        Error::new(
            StatusCode::NOT_FOUND,
            "not_found",
            format!("no UI file {file:?}"),
        )
    })?;
    Ok((
        [
            (header::CONTENT_TYPE, *ctype),
            (header::CACHE_CONTROL, "no-cache"),
        ],
        *body,
    )
        .into_response())
}

#[cfg(test)]
mod tests {
    #[test]
    fn every_preset_is_a_job_spec() {
        for (name, text) in super::PRESETS {
            let spec: Result<aviary_proto::jobs::JobSpec, _> = serde_json::from_str(text);
            assert!(spec.is_ok(), "{name}: {spec:?}");
        }
    }
}
