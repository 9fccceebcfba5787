//! `aviary serve` end to end: a real job submitted over HTTP, its SSE stream followed to the
//! end, a checkpoint and an episode downloaded and checked, the finished job flown live
//! (`flights.rs`); bad input answered with the right
//! 4xx and nothing stored; a server killed with SIGKILL mid-job resumes it on restart.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use aviary_learners::checkpoint;
use aviary_learners::resnet8::ResNet8Config;
use aviary_tests::openapi::Spec;
use aviary_tests::server::{Server, follow_sse, request};
use sha2::{Digest, Sha256};

const TOKEN: &str = "test-token-0123456789";

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("aviary-e2e-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn tiny_orchard(job_id: &str, student_steps: u64, checkpoint_every: u64) -> String {
    serde_json::json!({
        "kind": "orchard-imitation",
        "job_id": job_id,
        "seed": 3,
        "config": {
            "teacher": {"episodes": 8, "batch": 8},
            "segmenter": {"steps": 20},
            "student": {"steps": student_steps, "checkpoint_every": checkpoint_every},
            "eval": {"head_on": 2, "hidden": 2, "no_fruit": 1, "per_occlusion_bin": 0, "batch": 4}
        }
    })
    .to_string()
}

fn is_terminal(e: &aviary_tests::server::SseEvent) -> bool {
    e.data["type"] == "state"
        && matches!(
            e.data["state"].as_str(),
            Some("succeeded" | "failed" | "cancelled")
        )
}

#[test]
fn a_submitted_job_streams_to_success_and_its_checkpoint_and_episode_download() {
    let dir = tmp("job");
    let server = Server::start(&dir, TOKEN, &[]);
    let health = request(&server.addr, "GET", "/healthz", None, &[], None);
    assert_eq!(health.status, 200);

    let spec = tiny_orchard("e2e-job-1", 120, 60);
    let r = server.request("POST", "/v1/jobs", Some(&spec));
    assert_eq!(r.status, 201, "{}", String::from_utf8_lossy(&r.body));
    let job = r.json();
    assert_eq!(job["id"], "e2e-job-1");
    assert_eq!(job["state"], "queued");
    // An idempotent retry returns the same job.
    let again = server.request("POST", "/v1/jobs", Some(&spec));
    assert_eq!(again.status, 200);
    assert_eq!(again.json()["id"], "e2e-job-1");

    let (status, events) = follow_sse(
        &server.addr,
        "/v1/jobs/e2e-job-1/events",
        TOKEN,
        None,
        |_| false,
    );
    assert_eq!(status, 200);
    let states: Vec<&str> = events
        .iter()
        .filter(|e| e.data["type"] == "state")
        .filter_map(|e| e.data["state"].as_str())
        .collect();
    assert_eq!(
        states,
        ["queued", "running", "succeeded"],
        "events: {events:?}"
    );
    let ids: Vec<u64> = events.iter().map(|e| e.id.unwrap()).collect();
    assert!(ids.windows(2).all(|w| w[1] == w[0] + 1), "ids {ids:?}");
    assert!(events.iter().any(|e| e.data["type"] == "metric"));
    assert!(events.iter().any(|e| e.data["type"] == "episode"));

    // Resuming with Last-Event-ID replays only what came after it.
    let mid = ids[ids.len() / 2];
    let (_, rest) = follow_sse(
        &server.addr,
        "/v1/jobs/e2e-job-1/events",
        TOKEN,
        Some(mid),
        |_| false,
    );
    assert_eq!(rest.first().and_then(|e| e.id), Some(mid + 1));
    assert!(rest.last().is_some_and(is_terminal));

    let job = server.request("GET", "/v1/jobs/e2e-job-1", None).json();
    assert_eq!(job["state"], "succeeded");
    assert!(job["finished_at"].as_f64().unwrap() >= job["started_at"].as_f64().unwrap());

    let m = server
        .request(
            "GET",
            "/v1/jobs/e2e-job-1/metrics?name=train/cross_entropy",
            None,
        )
        .json();
    assert!(!m["points"].as_array().unwrap().is_empty(), "{m}");
    let logs = server.request("GET", "/v1/jobs/e2e-job-1/logs", None);
    assert!(String::from_utf8_lossy(&logs.body).contains("state succeeded"));

    let checkpoint = its_checkpoint_downloads_matches_and_loads(&server, &dir);
    its_episode_log_reads_back_as_mcap(&server);
    crate::flights::an_orchard_job_flies_an_episode(&server, &dir, "e2e-job-1");
    every_route_answers_as_documented_and_the_job_deletes(&server, &spec, &checkpoint);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The finished job's checkpoint downloads whole and by byte ranges, matches its listed checksum,
/// and loads.
fn its_checkpoint_downloads_matches_and_loads(server: &Server, dir: &Path) -> String {
    // A checkpoint downloads, matches its listed checksum and loads.
    let cks = server
        .request("GET", "/v1/jobs/e2e-job-1/checkpoints", None)
        .json();
    let student = cks
        .as_array()
        .unwrap()
        .iter()
        .rev()
        .find(|c| c["name"].as_str().unwrap().starts_with("student-"))
        .expect("a student checkpoint")
        .clone();
    let name = student["name"].as_str().unwrap();
    let local = dir.join("download").join(name);
    std::fs::create_dir_all(&local).unwrap();
    for f in student["files"].as_array().unwrap() {
        let f = f.as_str().unwrap();
        let r = server.request(
            "GET",
            &format!("/v1/jobs/e2e-job-1/checkpoints/{name}?file={f}"),
            None,
        );
        assert_eq!(r.status, 200, "{f}");
        if f == "model.safetensors" {
            let sha: String = Sha256::digest(&r.body)
                .iter()
                .map(|b| format!("{b:02x}"))
                .collect();
            assert_eq!(sha, student["sha256"].as_str().unwrap());
        }
        std::fs::write(local.join(f), &r.body).unwrap();
    }
    let cfg = checkpoint::load_config(&local).unwrap();
    let Some(rc) = cfg.model.config::<ResNet8Config>() else {
        panic!("not a ResNet8 checkpoint")
    };
    let device = burn::tensor::Device::flex();
    checkpoint::load_weights(&local, rc.init(&device), false).unwrap();
    // Byte ranges.
    let part = request(
        &server.addr,
        "GET",
        &format!("/v1/jobs/e2e-job-1/checkpoints/{name}?file=model.safetensors"),
        Some(TOKEN),
        &[("Range", "bytes=0-9")],
        None,
    );
    assert_eq!(part.status, 206);
    assert_eq!(part.body.len(), 10);
    name.to_string()
}

/// The finished job's episode log downloads and reads back as MCAP with the expected channels.
fn its_episode_log_reads_back_as_mcap(server: &Server) {
    // An episode log downloads and reads back as MCAP with the expected channels.
    let eps = server
        .request("GET", "/v1/jobs/e2e-job-1/episodes", None)
        .json();
    let listed = eps["episodes"].as_array().unwrap();
    assert_eq!(listed.len(), 2, "{eps}");
    assert!(listed[0]["file"].as_str().unwrap().ends_with(".mcap"));
    let ep = server.request("GET", "/v1/jobs/e2e-job-1/episodes/0", None);
    assert_eq!(ep.status, 200);
    assert_eq!(ep.body.len() as u64, listed[0]["bytes"].as_u64().unwrap());
    let log = aviary_server::episode_log::mcap_reader::read_bytes(&ep.body).unwrap();
    aviary_tests::episode_log::check_episode_log(&log, "orchard");
}

/// The OpenAPI document lists every route and every route's answers match it (`name` is a
/// checkpoint of the job); `/metrics` counts the
/// job; deleting it removes it.
fn every_route_answers_as_documented_and_the_job_deletes(server: &Server, spec: &str, name: &str) {
    // The OpenAPI document lists every route, and every route's answers match it.
    let api = Spec::fetch(server);
    let ops: Vec<(String, String)> = api.operations();
    let expected = [
        ("DELETE", "/v1/jobs/{id}"),
        ("GET", "/healthz"),
        ("GET", "/metrics"),
        ("GET", "/openapi.json"),
        ("GET", "/v1/jobs"),
        ("GET", "/v1/jobs/{id}"),
        ("GET", "/v1/jobs/{id}/checkpoints"),
        ("GET", "/v1/jobs/{id}/checkpoints/{name}"),
        ("GET", "/v1/jobs/{id}/episodes"),
        ("GET", "/v1/jobs/{id}/episodes/{n}"),
        ("GET", "/v1/jobs/{id}/events"),
        ("GET", "/v1/jobs/{id}/logs"),
        ("GET", "/v1/jobs/{id}/metrics"),
        ("POST", "/v1/jobs"),
        ("POST", "/v1/jobs/{id}/cancel"),
        ("GET", "/v1/jobs/{id}/remote/task"),
        ("POST", "/v1/jobs/{id}/remote/events"),
        ("PUT", "/v1/jobs/{id}/remote/files"),
        ("POST", "/v1/jobs/{id}/remote/episodes/{n}"),
        ("GET", "/v1/objects"),
        ("POST", "/v1/objects"),
        ("GET", "/v1/objects/{name}"),
        ("DELETE", "/v1/objects/{name}"),
        ("GET", "/v1/objects/{name}/images/{i}"),
        ("GET", "/v1/flights"),
        ("POST", "/v1/flights"),
        ("GET", "/v1/flights/{id}"),
        ("DELETE", "/v1/flights/{id}"),
        ("GET", "/v1/flights/{id}/events"),
        ("GET", "/v1/flights/{id}/log"),
        ("GET", "/v1/layouts"),
        ("GET", "/"),
        ("GET", "/ui/{file}"),
    ];
    let mut expected: Vec<(String, String)> = expected
        .iter()
        .map(|(m, p)| (m.to_string(), p.to_string()))
        .collect();
    expected.sort();
    assert_eq!(ops, expected);
    let open = |path: &str| request(&server.addr, "GET", path, None, &[], None);
    api.check("GET", "/healthz", &open("/healthz"));
    api.check("GET", "/metrics", &open("/metrics"));
    api.check("GET", "/openapi.json", &open("/openapi.json"));
    api.check("GET", "/", &open("/"));
    api.check("GET", "/ui/{file}", &open("/ui/presets.json"));
    api.check("GET", "/ui/{file}", &open("/ui/nope.js"));
    let id = "/v1/jobs/e2e-job-1";
    for (m, template, path, body) in [
        ("POST", "/v1/jobs", "/v1/jobs".to_string(), Some(spec)),
        ("GET", "/v1/jobs", "/v1/jobs?limit=5".to_string(), None),
        ("GET", "/v1/jobs", "/v1/jobs?state=bogus".to_string(), None),
        ("GET", "/v1/jobs/{id}", id.to_string(), None),
        ("POST", "/v1/jobs/{id}/cancel", format!("{id}/cancel"), None),
        ("GET", "/v1/jobs/{id}/events", format!("{id}/events"), None),
        (
            "GET",
            "/v1/jobs/{id}/metrics",
            format!("{id}/metrics"),
            None,
        ),
        (
            "GET",
            "/v1/jobs/{id}/metrics",
            format!("{id}/metrics?name=train/cross_entropy"),
            None,
        ),
        ("GET", "/v1/jobs/{id}/logs", format!("{id}/logs"), None),
        (
            "GET",
            "/v1/jobs/{id}/checkpoints",
            format!("{id}/checkpoints"),
            None,
        ),
        (
            "GET",
            "/v1/jobs/{id}/checkpoints/{name}",
            format!("{id}/checkpoints/{name}?file=config.json"),
            None,
        ),
        (
            "GET",
            "/v1/jobs/{id}/checkpoints/{name}",
            format!("{id}/checkpoints/nope"),
            None,
        ),
        (
            "GET",
            "/v1/jobs/{id}/episodes",
            format!("{id}/episodes"),
            None,
        ),
        (
            "GET",
            "/v1/jobs/{id}/episodes/{n}",
            format!("{id}/episodes/1"),
            None,
        ),
        (
            "GET",
            "/v1/jobs/{id}/episodes/{n}",
            format!("{id}/episodes/99"),
            None,
        ),
        ("GET", "/v1/jobs/{id}", "/v1/jobs/unknown".to_string(), None),
    ] {
        api.check(m, template, &server.request(m, &path, body));
    }
    flight_routes_answer_as_documented(server, &api);
    api.check(
        "GET",
        "/v1/jobs",
        &request(&server.addr, "GET", "/v1/jobs", None, &[], None),
    );

    let prom = request(&server.addr, "GET", "/metrics", None, &[], None);
    let text = String::from_utf8_lossy(&prom.body);
    assert!(
        text.contains("aviary_jobs{state=\"succeeded\"} 1"),
        "{text}"
    );

    let deleted = server.request("DELETE", "/v1/jobs/e2e-job-1", None);
    api.check("DELETE", "/v1/jobs/{id}", &deleted);
    assert_eq!(deleted.status, 204);
    assert_eq!(
        server.request("GET", "/v1/jobs/e2e-job-1", None).status,
        404
    );
}

/// The flight routes answer as documented: a flight of a job that is no policy (refused), the
/// list, a flight that does not exist, a layout (the flights tests fly real flights).
fn flight_routes_answer_as_documented(server: &Server, api: &Spec) {
    for (m, template, path, body) in [
        (
            "POST",
            "/v1/flights",
            "/v1/flights",
            Some(r#"{"job": "e2e-job-1", "instruction": "go"}"#),
        ),
        ("GET", "/v1/flights", "/v1/flights", None),
        ("GET", "/v1/flights/{id}", "/v1/flights/flight-000042", None),
        (
            "GET",
            "/v1/layouts",
            "/v1/layouts?world=arena-large&seed=3",
            None,
        ),
    ] {
        api.check(m, template, &server.request(m, path, body));
    }
}

#[test]
fn bad_requests_get_the_right_4xx_with_a_json_error_and_store_nothing() {
    let dir = tmp("bad");
    let server = Server::start(&dir, TOKEN, &["--body-limit", "4096"]);
    let api = Spec::fetch(&server);
    let post = |body: &str| {
        let r = server.request("POST", "/v1/jobs", Some(body));
        api.check("POST", "/v1/jobs", &r);
        r
    };
    let check = |r: aviary_tests::server::Response, status: u16, field: Option<&str>| {
        assert_eq!(r.status, status, "{}", String::from_utf8_lossy(&r.body));
        let j = r.json();
        assert!(j["error"].is_string() && j["message"].is_string(), "{j}");
        if let Some(f) = field {
            assert_eq!(j["field"], f, "{j}");
        }
    };
    check(post("{\"kind\": "), 400, None);
    check(post(r#"{"kind": "juggling"}"#), 422, Some("kind"));
    check(
        post(r#"{"kind": "rollout", "rollout": {"episodes": 0}}"#),
        422,
        Some("rollout.episodes"),
    );
    check(
        post(r#"{"kind": "rollout", "rollout": {"world": "moon"}}"#),
        422,
        Some("rollout.world"),
    );
    check(
        post(r#"{"kind": "orchard-dagger", "config": {"student": {"batch": 0}}}"#),
        422,
        Some("config.student.batch"),
    );
    check(
        post(r#"{"kind": "rollout", "job_id": "no spaces allowed"}"#),
        422,
        Some("job_id"),
    );
    check(
        post(r#"{"kind": "rollout", "colour": 3}"#),
        422,
        Some("colour"),
    );
    let big = format!(
        r#"{{"kind": "rollout", "config": {{"x": "{}"}}}}"#,
        "a".repeat(10_000)
    );
    check(post(&big), 413, None);

    let no_token = request(&server.addr, "GET", "/v1/jobs", None, &[], None);
    check(no_token, 401, None);
    let wrong = request(&server.addr, "GET", "/v1/jobs", Some("nope"), &[], None);
    check(wrong, 401, None);
    let no_token_post = request(
        &server.addr,
        "POST",
        "/v1/jobs",
        None,
        &[],
        Some(br#"{"kind": "rollout"}"#),
    );
    check(no_token_post, 401, None);

    check(server.request("GET", "/v1/jobs/missing", None), 404, None);
    check(
        server.request("POST", "/v1/jobs/missing/cancel", None),
        404,
        None,
    );
    check(
        server.request("DELETE", "/v1/jobs/missing", None),
        404,
        None,
    );
    check(
        server.request("GET", "/v1/jobs/missing/events", None),
        404,
        None,
    );
    check(
        server.request("GET", "/v1/jobs/missing/checkpoints", None),
        404,
        None,
    );
    check(
        server.request("GET", "/v1/jobs?state=sleeping", None),
        400,
        Some("state"),
    );

    let list = server.request("GET", "/v1/jobs", None).json();
    assert_eq!(list["total"], 0, "something was stored: {list}");
    let _ = std::fs::remove_dir_all(&dir);
}

fn wait_for(what: &str, limit: Duration, mut f: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !f() {
        assert!(t0.elapsed() < limit, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn a_job_interrupted_by_sigkill_resumes_from_its_checkpoint_after_restart() {
    let dir = tmp("crash");
    let mut server = Server::start(&dir, TOKEN, &[]);
    // A finished job whose data must survive untouched.
    let rollout = r#"{"kind": "rollout", "job_id": "other", "seed": 5, "rollout": {"world": "orchard", "scenario": "head-on", "episodes": 2}}"#;
    assert_eq!(
        server.request("POST", "/v1/jobs", Some(rollout)).status,
        201
    );
    let (_, ev) = follow_sse(&server.addr, "/v1/jobs/other/events", TOKEN, None, |_| {
        false
    });
    assert!(
        ev.last().is_some_and(|e| e.data["state"] == "succeeded"),
        "{ev:?}"
    );
    let other_before = (
        server.request("GET", "/v1/jobs/other", None).body,
        server.request("GET", "/v1/jobs/other/logs", None).body,
        server
            .request("GET", "/v1/jobs/other/episodes/1", None)
            .body,
    );

    let spec = tiny_orchard("crash-job", 400, 50);
    assert_eq!(server.request("POST", "/v1/jobs", Some(&spec)).status, 201);
    wait_for("a student checkpoint", Duration::from_secs(600), || {
        let r = server
            .request("GET", "/v1/jobs/crash-job/checkpoints", None)
            .json();
        r.as_array().is_some_and(|a| {
            a.iter().any(|c| {
                c["name"]
                    .as_str()
                    .is_some_and(|n| n.starts_with("student-"))
            })
        })
    });
    server.kill();

    let server = Server::start(&dir, TOKEN, &[]);
    let (_, events) = follow_sse(
        &server.addr,
        "/v1/jobs/crash-job/events",
        TOKEN,
        None,
        |_| false,
    );
    assert!(
        events
            .last()
            .is_some_and(|e| e.data["state"] == "succeeded"),
        "{:?}",
        events.last()
    );
    let logs =
        String::from_utf8_lossy(&server.request("GET", "/v1/jobs/crash-job/logs", None).body)
            .into_owned();
    assert!(logs.contains("resuming the student at step"), "{logs}");
    assert!(logs.contains("server restarted"), "{logs}");
    let other_after = (
        server.request("GET", "/v1/jobs/other", None).body,
        server.request("GET", "/v1/jobs/other/logs", None).body,
        server
            .request("GET", "/v1/jobs/other/episodes/1", None)
            .body,
    );
    assert!(other_before == other_after, "the other job's data changed");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_cli_client_submits_follows_lists_and_downloads() {
    use std::process::Command;
    let dir = tmp("cli");
    let server = Server::start(&dir.join("data"), TOKEN, &[]);
    let url = format!("http://{}", server.addr);
    let aviary = |args: &[&str]| {
        let out = Command::new(aviary_tests::server::aviary_bin())
            .args(args)
            .args(["--server", &url, "--token", TOKEN])
            .current_dir(&dir)
            .output()
            .unwrap();
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stdout).into_owned(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let spec = dir.join("rollout.json");
    std::fs::write(
        &spec,
        r#"{"kind": "rollout", "job_id": "cli-job", "seed": 4, "rollout": {"world": "arena-cage", "episodes": 2}}"#,
    )
    .unwrap();
    let (code, out, err) = aviary(&["submit", spec.to_str().unwrap()]);
    assert_eq!(code, Some(0), "{err}");
    let job: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(job["id"], "cli-job");

    // Follows the job to its end: state changes and metrics, live.
    let (code, out, err) = aviary(&["logs", "cli-job", "--follow"]);
    assert_eq!(code, Some(0), "{err}");
    assert!(out.contains("state running"), "{out}");
    assert!(out.contains("metric rollout/success_rate"), "{out}");
    assert!(out.trim_end().ends_with("state succeeded"), "{out}");

    let (code, out, _) = aviary(&["jobs"]);
    assert_eq!(code, Some(0));
    assert!(
        out.lines()
            .any(|l| l.starts_with("cli-job") && l.contains("succeeded")),
        "{out}"
    );

    let (code, out, err) = aviary(&["download", "cli-job", "--episode", "1"]);
    assert_eq!(code, Some(0), "{err}");
    let got: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    let file = dir.join(got["file"].as_str().unwrap());
    let log = aviary_server::episode_log::read_mcap(&file).unwrap();
    aviary_tests::episode_log::check_episode_log(&log, "arena-cage");
    assert_eq!(log.channels["/instruction"].messages, 1);

    // Mistakes are the user's to fix: exit code 2 and a message naming what is wrong.
    let (code, _, err) = aviary(&["download", "cli-job"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("no checkpoints"), "{err}");
    let (code, _, err) = aviary(&["download", "nope", "--episode", "0"]);
    assert_eq!(code, Some(2), "{err}");
    let (code, _, err) = aviary(&["jobs", "--state", "sleeping"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--state"), "{err}");
    let bad = dir.join("bad.json");
    std::fs::write(&bad, r#"{"kind": "rollout", "rollout": {"episodes": 0}}"#).unwrap();
    let (code, _, err) = aviary(&["submit", bad.to_str().unwrap()]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("rollout.episodes"), "{err}");
    let (code, _, err) = Command::new(aviary_tests::server::aviary_bin())
        .args(["jobs", "--server", &url, "--token", "wrong"])
        .output()
        .map(|o| {
            (
                o.status.code(),
                (),
                String::from_utf8_lossy(&o.stderr).into_owned(),
            )
        })
        .unwrap();
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("401"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
