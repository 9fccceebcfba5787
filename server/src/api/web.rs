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
        "fly.js",
        "text/javascript; charset=utf-8",
        include_str!("../../../web-client/fly.js"),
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

/// A job preset of the submit page: one of `examples/jobs/`, with what it runs and roughly
/// how long that takes.
struct Preset {
    name: &'static str,
    runs: &'static str,
    duration: &'static str,
    spec: &'static str,
}

/// The presets, in the order the submit page offers them: the quick check first.
const PRESETS: &[Preset] = &[
    Preset {
        name: "smoke",
        runs: "A real orchard imitation run at toy size (16 teacher episodes, 60 segmenter and 300 \
               student steps, 10 evaluation episodes). It writes checkpoints and episode logs: \
               for checking an installation, not for results.",
        duration: "about 2 minutes on 2 cores",
        spec: include_str!("../../../examples/jobs/smoke.json"),
    },
    Preset {
        name: "pvn2-toy",
        runs: "A real PVN2 instruction-following run at toy size (96 oracle flights, 288 Stage 1 \
               and 400 Stage 2 steps on small networks, 40 evaluation episodes each for the \
               student, the oracle and the instruction-blind baseline). Logs episodes with the \
               predicted visitation maps: for trying an installation, not for results.",
        duration: "about a minute on 2 cores",
        spec: include_str!("../../../examples/jobs/pvn2-toy.json"),
    },
    Preset {
        name: "pvn2-sureal-toy",
        runs: "The pvn2-toy run followed by SuReAL at toy size: 6 PPO iterations of 4 rollouts \
               on Stage 2 while Stage 1 keeps training on the oracle flights plus the visited \
               states; streams the RL metrics. For trying SuReAL, not for results.",
        duration: "about two minutes on 2 cores",
        spec: include_str!("../../../examples/jobs/pvn2-sureal-toy.json"),
    },
    Preset {
        name: "grounding-toy",
        runs: "Few-shot object grounding at toy size: the objectness segmenter and the crop and \
               phrase embeddings trained on 120 AR frames, then evaluated with this server's \
               object database on frames and two logged instruction flights of the held-out \
               objects (add them on the Objects page first, or they are not asked about).",
        duration: "about 2 minutes on 2 cores",
        spec: include_str!("../../../examples/jobs/grounding-toy.json"),
    },
    Preset {
        name: "pvn2-few-shot-toy",
        runs: "Few-shot PVN2 at toy size: grounding networks trained on 120 AR frames, then \
               96 oracle flights in arenas of the training objects, each frame grounded \
               through the built-in object database; Stage 1 learns visitation from the \
               reference masks and placeholder contexts alone (no image features), then \
               Stage 2 and 40 evaluation episodes. For trying few-shot PVN2, not for results.",
        duration: "about 2 minutes on 2 cores",
        spec: include_str!("../../../examples/jobs/pvn2-few-shot-toy.json"),
    },
    Preset {
        name: "rollout",
        runs: "The expert flies 16 orchard episodes with the fruit hidden; every episode is \
               logged (MCAP) to open in the episode viewer.",
        duration: "about a minute",
        spec: include_str!("../../../examples/jobs/rollout.json"),
    },
    Preset {
        name: "orchard-imitation",
        runs: "The documented default orchard learner without DAgger: 400 teacher episodes, the \
               U-Net segmenter, 5,000 ResNet8 imitation steps, 360 evaluation episodes.",
        duration: "about 8-12 minutes on 2 cores",
        spec: include_str!("../../../examples/jobs/orchard-imitation.json"),
    },
    Preset {
        name: "orchard-dagger",
        runs: "The full default orchard learner: imitation followed by 3,000 steps of \
               synchronous DAgger in 6 rounds (BENCHMARKS.md, three seeds: 83.8% success \
               overall, 78.3% on hidden fruit).",
        duration: "about 13-15 minutes on 2 cores",
        spec: include_str!("../../../examples/jobs/orchard-dagger.json"),
    },
    Preset {
        name: "pvn2-supervised",
        runs: "The documented default PVN2 learner (drif's network sizes): oracle flights over \
               generated 1-2 segment arena-cage instructions starting along their paths, \
               Stage 1 visitation prediction, Stage 2 by behaviour cloning and DAgger on \
               ground-truth maps, 400 evaluation episodes of each start-heading task against \
               the oracle and the instruction-blind baseline (BENCHMARKS.md: 37.5% along-path, \
               17.0% random-heading).",
        duration: "about an hour on 2 cores",
        spec: include_str!("../../../examples/jobs/pvn2-supervised.json"),
    },
    Preset {
        name: "pvn2-sureal",
        runs: "PVN2 at drif's sizes trained by SuReAL: the pvn2-supervised stages, then 150 PPO \
               iterations of 20 rollouts on Stage 2 (intrinsic rewards) while Stage 1 keeps \
               training on the oracle flights plus every visited state, then the same \
               evaluation.",
        duration: "not measured yet: the supervised stages take about an hour on 2 cores, \
                   SuReAL's iterations come on top",
        spec: include_str!("../../../examples/jobs/pvn2-sureal.json"),
    },
];

/// One preset of `GET /ui/presets.json`.
#[derive(Debug, serde::Serialize, utoipa::ToSchema)]
pub struct PresetInfo {
    /// Its name (the file name in `examples/jobs/` without `.json`).
    pub name: &'static str,
    /// What it runs.
    pub runs: &'static str,
    /// Roughly how long it takes.
    pub duration: &'static str,
    /// The job spec to submit.
    #[schema(value_type = Object)]
    pub spec: serde_json::Value,
}

fn presets_json() -> String {
    let list: Vec<PresetInfo> = PRESETS
        .iter()
        .map(|p| PresetInfo {
            name: p.name,
            runs: p.runs,
            duration: p.duration,
            // The presets are this repository's own files (checked by a test); one that does
            // not parse is shown as a string rather than failing the page.
            spec: serde_json::from_str(p.spec).unwrap_or_else(|_| serde_json::Value::from(p.spec)),
        })
        .collect();
    serde_json::to_string(&list).unwrap_or_else(|_| "[]".into())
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
    params(("file" = String, Path, description = "app.js, chart.js, mcap.js, style.css or presets.json (the submit page's presets: name, what it runs, duration, spec)")),
    responses(
        (status = 200, description = "The file", content(
            (String = "text/javascript"), (String = "text/css"), (Vec<PresetInfo> = "application/json"))),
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
        for p in super::PRESETS {
            let value: serde_json::Value = serde_json::from_str(p.spec).unwrap_or_default();
            let spec = crate::jobs::kinds::parse_spec(&value);
            assert!(spec.is_ok(), "{}: {spec:?}", p.name);
        }
        assert_eq!(
            super::PRESETS[0].name,
            "smoke",
            "the submit page opens on the first"
        );
    }
}
