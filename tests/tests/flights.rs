//! Live flights over HTTP against the trained `pvn2-toy` job of `pvn2_job.rs` (one training
//! serves both): a layout to talk about; bad requests refused naming their field with nothing
//! started; a generated instruction flown at full speed, decision by decision, whose summary
//! scores exactly what `aviary eval pvn2 --instructions` scores for the same instruction,
//! layout and start (both build and fly the episode the same way), and whose MCAP log holds
//! the visitation channels; a typed instruction with an unknown word; the flight limit (429
//! with `Retry-After`), `DELETE`, and a watcher hanging up stopping its flight; `aviary fly`;
//! the Python client generated from `/openapi.json` through a flight's lifecycle. And an
//! orchard job's flight (called by the server test with its finished orchard job): an
//! episode of a scenario flown decision by decision, with the U-Net's mask and the rule of
//! each action, ending exactly as `aviary eval orchard` flies the same episode.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use aviary_proto::flights::{Flight, FlightEvent, FlightState, FlightSummary, Layout};
use aviary_proto::{EpisodeSpec, PolicySpec, WorldKind, WorldSpec};
use aviary_sim::episode::Task;
use aviary_sim::instructions::{InstructionRecord, InstructionSet};
use aviary_tests::server::{Server, aviary_bin, follow_sse};

/// The generated layout and instruction every check flies.
const SEED: u64 = 11;

fn post(server: &Server, body: &serde_json::Value) -> aviary_tests::server::Response {
    server.request("POST", "/v1/flights", Some(&body.to_string()))
}

fn flight_of(r: &aviary_tests::server::Response) -> Flight {
    assert_eq!(r.status, 201, "{}", String::from_utf8_lossy(&r.body));
    serde_json::from_slice(&r.body).unwrap()
}

/// Every event of flight `id`, to the end of its stream.
fn events(server: &Server, id: &str) -> Vec<FlightEvent> {
    let (status, evs) = follow_sse(
        &server.addr,
        &format!("/v1/flights/{id}/events"),
        &server.token,
        None,
        |_| false,
    );
    assert_eq!(status, 200);
    evs.iter()
        .map(|e| serde_json::from_value(e.data.clone()).unwrap())
        .collect()
}

/// The decision events of a flight's stream, in order.
fn decisions_of(events: &[FlightEvent]) -> Vec<&aviary_proto::flights::FlightDecision> {
    events
        .iter()
        .filter_map(|e| match e {
            FlightEvent::Decision(d) => Some(d),
            _ => None,
        })
        .collect()
}

fn summary_of(events: &[FlightEvent]) -> (FlightState, FlightSummary) {
    match events.last() {
        Some(FlightEvent::Summary { state, summary }) => (*state, summary.clone()),
        other => panic!("the stream did not end with a summary: {other:?}"),
    }
}

fn wait_state(server: &Server, id: &str, want: FlightState, limit: Duration) -> Flight {
    let t0 = Instant::now();
    loop {
        let f: Flight = serde_json::from_slice(
            &server
                .request("GET", &format!("/v1/flights/{id}"), None)
                .body,
        )
        .unwrap();
        if f.state == want {
            return f;
        }
        assert!(
            t0.elapsed() < limit,
            "flight {id} is {:?}, not {want:?}",
            f.state
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The flights checks (called by the toy PVN2 test once its job has succeeded).
pub(crate) fn live_flights_fly_the_trained_job(server: &Server, data_dir: &Path, job: &str) {
    let layout: Layout = serde_json::from_slice(
        &server
            .request(
                "GET",
                &format!("/v1/layouts?world=arena-cage&seed={SEED}"),
                None,
            )
            .body,
    )
    .unwrap();
    assert!(!layout.landmarks.is_empty() && !layout.generated_instruction.is_empty());
    assert!(layout.landmarks.iter().all(|l| !l.phrases.is_empty()));
    assert!(
        layout.top_down_png.starts_with("iVBORw0KGgo"),
        "a base64 PNG"
    );
    let r = server.request("GET", "/v1/layouts?world=orchard", None);
    assert_eq!((r.status, r.json()["field"].as_str()), (400, Some("world")));

    refuses_bad_requests(server, job, &layout);
    generated_flight_scores_as_the_evaluation_does(server, data_dir, job);
    typed_flight_names_landmarks_and_unknown_words(server, job, &layout);
    the_limit_delete_and_hanging_up(server, job);
    the_cli_flies(server, job);
    a_generated_client_parses_a_flight(server, data_dir, job);
}

/// The Python client generated from `/openapi.json` parses a flight's whole lifecycle.
fn a_generated_client_parses_a_flight(server: &Server, data_dir: &Path, job: &str) {
    use aviary_tests::python::{generate_client, python, workspace_root};
    let dir = data_dir.join("generated-client");
    generate_client(&server.addr, &dir);
    let out = Command::new(python())
        .current_dir(&dir)
        .env("PYTHONPATH", &dir)
        .arg(workspace_root().join("tests/python/generated_client_flight.py"))
        .args([&format!("http://{}", server.addr), &server.token, job])
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "the generated client failed:\n{text}");
    assert!(text.contains("flight lifecycle: ok"), "{text}");
}

fn refuses_bad_requests(server: &Server, job: &str, layout: &Layout) {
    let before = server.request("GET", "/v1/flights", None).json();
    let l = &layout.landmarks[0];
    let cases = [
        (
            serde_json::json!({"job": job, "instruction": "  "}),
            "instruction",
        ),
        (
            serde_json::json!({"job": job, "instruction": "a".repeat(501)}),
            "instruction",
        ),
        (serde_json::json!({"job": job}), "instruction"),
        (
            serde_json::json!({"job": "no-such-job", "instruction": "go"}),
            "job",
        ),
        (
            serde_json::json!({"job": job, "instruction": "go", "checkpoint": "stage2"}),
            "checkpoint",
        ),
        (
            serde_json::json!({"job": job, "instruction": "go", "max_actions": 0}),
            "max_actions",
        ),
        (
            serde_json::json!({"job": job, "instruction": "go", "world": "orchard"}),
            "world",
        ),
        (
            serde_json::json!({"job": job, "instruction": "go", "layout_seed": SEED,
                "start": {"x": l.position[0], "y": l.position[1], "yaw": 0.0}}),
            "start.x",
        ),
        (
            serde_json::json!({"job": job, "instruction": "go", "start": {"x": 1.0, "y": -3.0, "yaw": 0.0}}),
            "start.y",
        ),
        (
            serde_json::json!({"job": job, "instruction": "go", "speed": "warp"}),
            "speed",
        ),
        (
            serde_json::json!({"job": job, "instruction": "go", "colour": "red"}),
            "colour",
        ),
        (
            serde_json::json!({"job": job, "instruction": "go", "scenario": "head-on"}),
            "scenario",
        ),
    ];
    for (body, field) in cases {
        let r = post(server, &body);
        assert_eq!(
            r.status,
            422,
            "{body}: {}",
            String::from_utf8_lossy(&r.body)
        );
        assert_eq!(r.json()["field"], field, "{body}: {}", r.json());
    }
    // A job that is not a policy (one that has not finished: the request module's tests).
    let r = server.request(
        "POST",
        "/v1/jobs",
        Some(r#"{"kind": "rollout", "job_id": "not-a-policy", "rollout": {"episodes": 1}}"#),
    );
    assert_eq!(r.status, 201);
    let r = post(
        server,
        &serde_json::json!({"job": "not-a-policy", "instruction": "go"}),
    );
    assert_eq!((r.status, r.json()["field"].as_str()), (422, Some("job")));
    assert_eq!(
        server.request("GET", "/v1/flights", None).json(),
        before,
        "nothing started"
    );
}

/// The generated instruction of layout `SEED` as an instruction file's record.
fn generated_record() -> InstructionRecord {
    let spec = EpisodeSpec::new(
        WorldSpec::preset(WorldKind::ArenaCage),
        SEED,
        PolicySpec::Expert,
    );
    let Task::Arena(t) = Task::from_spec(&spec).unwrap() else {
        panic!("an arena task");
    };
    InstructionRecord::from_instruction(WorldKind::ArenaCage, &t.arena, &t.instruction)
}

fn generated_flight_scores_as_the_evaluation_does(server: &Server, data_dir: &Path, job: &str) {
    let flight = flight_of(&post(
        server,
        &serde_json::json!({"job": job, "layout_seed": SEED, "instruction_from": "generated", "speed": "max"}),
    ));
    let record = generated_record();
    assert_eq!(flight.instruction, record.text);
    assert_eq!(flight.ground_truth_path.as_ref(), Some(&record.path));
    let evs = events(server, &flight.id);
    let (state, summary) = summary_of(&evs);
    assert_eq!(state, FlightState::Finished);
    let decisions = decisions_of(&evs);
    assert_eq!(decisions.len(), summary.decisions);
    for (i, d) in decisions.iter().enumerate() {
        assert_eq!(d.index, i);
        assert!(d.frame_png.starts_with("iVBORw0KGgo"));
        let v = d.visitation.as_ref().expect("visitation on every decision");
        assert_eq!(v.trajectory.len(), v.cells * v.cells);
        let mass: f32 = v.trajectory.iter().sum::<f32>() + v.outside[0];
        assert!(mass > 0.5 && mass < 1.5, "trajectory mass {mass}");
    }

    // `aviary eval pvn2` on the same instruction as a one-record file.
    let file = data_dir.join("flight-instruction.json");
    let set = InstructionSet {
        instructions: vec![record],
    };
    std::fs::write(&file, set.to_json()).unwrap();
    let out = Command::new(aviary_bin())
        .args(["eval", "pvn2", "--json", "--checkpoint"])
        .arg(data_dir.join("jobs").join(job).join("run"))
        .arg("--instructions")
        .arg(&file)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let m = &report["results"][0]["metrics"];
    assert_eq!(summary.success, m["success"].as_bool(), "{m}");
    assert_eq!(summary.emd_m, m["emd"].as_f64(), "{m}");

    // The log: the episode channels and one map per decision.
    let r = server.request("GET", &format!("/v1/flights/{}/log", flight.id), None);
    assert_eq!(r.status, 200);
    let path = data_dir.join("flight.mcap");
    std::fs::write(&path, &r.body).unwrap();
    let log = aviary_server::episode_log::read_mcap(&path).unwrap();
    aviary_tests::episode_log::check_episode_log(&log, "arena-cage");
    for topic in ["/pvn/visitation", "/pvn/goal"] {
        assert_eq!(
            log.channels[topic].messages, summary.decisions as u64,
            "{topic}"
        );
    }
}

fn typed_flight_names_landmarks_and_unknown_words(server: &Server, job: &str, layout: &Layout) {
    let l = &layout.landmarks[0];
    let text = format!("fly zorblax towards {} and stop", l.phrases[0]);
    let flight = flight_of(&post(
        server,
        &serde_json::json!({"job": job, "layout_seed": SEED, "instruction": text, "speed": "max", "max_actions": 6}),
    ));
    assert_eq!(flight.ground_truth_path, None);
    assert_eq!(
        (flight.start.x, flight.start.y),
        (layout.start.x, layout.start.y)
    );
    let (state, summary) = summary_of(&events(server, &flight.id));
    assert_eq!(state, FlightState::Finished);
    assert!(summary.decisions <= 6, "{summary:?}");
    assert!(
        ["stopped", "timed-out", "crashed"].contains(&summary.ended.as_str()),
        "{summary:?}"
    );
    assert_eq!(summary.unknown_words, ["zorblax"]);
    assert!(
        summary.landmarks.iter().any(|n| n.name == l.name),
        "{summary:?}"
    );
    assert_eq!((summary.success, summary.emd_m), (None, None), "not scored");
    let stored = wait_state(
        server,
        &flight.id,
        FlightState::Finished,
        Duration::from_secs(5),
    );
    assert_eq!(stored.summary.as_ref(), Some(&summary));
}

fn the_limit_delete_and_hanging_up(server: &Server, job: &str) {
    // Two real-time flights of the whole horizon fill the server's two slots.
    let slow =
        serde_json::json!({"job": job, "layout_seed": SEED, "instruction": "go to the tree"});
    let a = flight_of(&post(server, &slow));
    let b = flight_of(&post(server, &slow));
    let r = post(server, &slow);
    assert_eq!(r.status, 429, "{}", String::from_utf8_lossy(&r.body));
    assert!(
        r.header("retry-after")
            .is_some_and(|v| v.parse::<u32>().is_ok())
    );

    // DELETE stops one at its next decision: a cancelled summary ends its stream.
    assert_eq!(
        server
            .request("DELETE", &format!("/v1/flights/{}", a.id), None)
            .status,
        200
    );
    let (state, summary) = summary_of(&events(server, &a.id));
    assert_eq!(
        (state, summary.ended.as_str()),
        (FlightState::Cancelled, "cancelled")
    );

    // A watcher that hangs up after the first decision stops the other within a second or so.
    let (_, seen) = follow_sse(
        &server.addr,
        &format!("/v1/flights/{}/events", b.id),
        &server.token,
        None,
        |_| true,
    );
    assert_eq!(seen.len(), 1);
    wait_state(
        server,
        &b.id,
        FlightState::Cancelled,
        Duration::from_secs(3),
    );
    let r = server.request("GET", &format!("/v1/flights/{}/log", b.id), None);
    assert_eq!(r.status, 200, "a cancelled flight has its log");
    let r = server.request("GET", "/v1/flights/flight-999999", None);
    assert_eq!(r.status, 404);
}

/// `aviary` pointed at `server` (its URL and token in the environment the CLI reads).
fn fly_cli(server: &Server) -> Command {
    let mut c = Command::new(aviary_bin());
    c.env("AVIARY_SERVER", format!("http://{}", server.addr))
        .env("AVIARY_TOKEN", &server.token);
    c
}

fn the_cli_flies(server: &Server, job: &str) {
    let out_file =
        std::env::temp_dir().join(format!("aviary-cli-flight-{}.mcap", std::process::id()));
    let out = fly_cli(server)
        .args([
            "fly",
            "--job",
            job,
            "--generated",
            "--fast",
            "--layout-seed",
        ])
        .arg(SEED.to_string())
        .arg("--out")
        .arg(&out_file)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let decisions = stdout.lines().filter(|l| l.starts_with('#')).count();
    assert!(decisions > 0, "{stdout}");
    assert!(
        stdout.contains("success") && stdout.contains("EMD"),
        "{stdout}"
    );
    assert!(
        std::fs::read(&out_file)
            .unwrap()
            .starts_with(b"\x89MCAP0\r\n")
    );
    let _ = std::fs::remove_file(&out_file);
    let bad = fly_cli(server)
        .args(["fly", "--job", job, "--instruction", ""])
        .output()
        .unwrap();
    assert_eq!(
        bad.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&bad.stderr)
    );
}

/// An orchard job's flight (called by the server test once its orchard job has succeeded):
/// requests with PVN2's fields refused naming them; the first head-on evaluation episode
/// flown at full speed, every decision with its frame, mask, waypoints and rule, ending as
/// `aviary eval orchard` ends the same episode; its log an orchard episode log.
pub(crate) fn an_orchard_job_flies_an_episode(server: &Server, data_dir: &Path, job: &str) {
    for (body, field) in [
        (
            serde_json::json!({"job": job, "instruction": "go"}),
            "instruction",
        ),
        (
            serde_json::json!({"job": job, "checkpoint": "student-1"}),
            "checkpoint",
        ),
        (
            serde_json::json!({"job": job, "world": "arena-cage"}),
            "world",
        ),
        (
            serde_json::json!({"job": job, "scenario": "sideways"}),
            "scenario",
        ),
    ] {
        let r = post(server, &body);
        assert_eq!(
            (r.status, r.json()["field"].as_str()),
            (422, Some(field)),
            "{body}"
        );
    }
    let flight = flight_of(&post(
        server,
        &serde_json::json!({"job": job, "scenario": "head-on", "speed": "max", "max_actions": 1000}),
    ));
    let plan = aviary_learners::orchard::live_flight::OrchardFlightPlan::new(
        aviary_proto::OrchardScenario::HeadOn,
        None,
    );
    assert_eq!(flight.world, WorldKind::Orchard);
    assert_eq!(flight.scenario, Some(aviary_proto::OrchardScenario::HeadOn));
    assert_eq!(flight.layout_seed, plan.seed);
    let start = plan.start().unwrap();
    assert_eq!(
        [flight.start.x, flight.start.y],
        [start.position[0], start.position[1]]
    );
    let evs = events(server, &flight.id);
    let (state, summary) = summary_of(&evs);
    assert_eq!(state, FlightState::Finished);
    let decisions = decisions_of(&evs);
    assert_eq!(decisions.len(), summary.decisions);
    assert!(!decisions.is_empty());
    for (i, d) in decisions.iter().enumerate() {
        assert_eq!(d.index, i);
        assert!(d.frame_png.starts_with("iVBORw0KGgo"));
        assert!(
            d.mask_png
                .as_deref()
                .is_some_and(|m| m.starts_with("iVBORw0KGgo"))
        );
        assert!(d.visitation.is_none());
        let mode = d.action.mode.as_deref().unwrap();
        assert!(
            ["network", "hold", "search", "hover"].contains(&mode),
            "{mode}"
        );
        assert!(d.action.waypoints.is_some());
    }

    // `aviary eval orchard` flies the same first head-on episode (alone in its batch).
    let episodes = data_dir.join("orchard-flight-episodes.jsonl");
    let out = Command::new(aviary_bin())
        .args([
            "eval",
            "orchard",
            "--json",
            "--episodes",
            "1",
            "--per-bin",
            "0",
            "--checkpoint",
        ])
        .arg(data_dir.join("jobs").join(job).join("run"))
        .arg("--episodes-out")
        .arg(&episodes)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&episodes).unwrap();
    let head_on: serde_json::Value = text
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .find(|e| e["group"] == "head_on")
        .unwrap();
    assert_eq!(head_on["seed"].as_u64(), Some(plan.seed));
    assert_eq!(
        Some(summary.sim_time_s),
        head_on["sim_time_s"].as_f64(),
        "{head_on}"
    );
    assert_eq!(
        summary.fruit_distance_m,
        head_on["goal_distance_m"].as_f64(),
        "{head_on}"
    );
    assert_eq!(summary.success, head_on["success"].as_bool(), "{head_on}");
    let ended = match head_on["outcome"].as_str().unwrap() {
        "success" => "reached",
        "crash" => "crashed",
        "left-path" => "left-area",
        _ => "timed-out",
    };
    assert_eq!(summary.ended, ended, "{head_on}");

    let r = server.request("GET", &format!("/v1/flights/{}/log", flight.id), None);
    assert_eq!(r.status, 200);
    let log = aviary_server::episode_log::mcap_reader::read_bytes(&r.body).unwrap();
    aviary_tests::episode_log::check_episode_log(&log, "orchard");
}
