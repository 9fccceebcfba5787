//! A job with `"executor": "ray"` end to end on a Ray head that this test starts on loopback
//! only (and stops with `ray stop --force` on every exit path, panics included): the server
//! submits it through the Ray Jobs API, the driver's learner and two rollout actors fly DAgger
//! through Ray's object store, the server is killed mid-job and restarted on its port, and
//! re-attaches to the same Ray job instead of submitting another; the job's events,
//! checkpoints and episode logs arrive as a local job's do. A second job is cancelled and its
//! Ray job stops.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use aviary_tests::python::{assemble_package, program, python};
use aviary_tests::server::{Server, request};

/// A free loopback port (the OS picks it; Ray binds it a moment later).
fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

/// Runs `cmd` to completion within `limit`, killing it otherwise; returns whether it succeeded.
fn run_bounded(mut cmd: Command, limit: Duration) -> bool {
    let Ok(mut child) = cmd.stdout(Stdio::null()).stderr(Stdio::inherit()).spawn() else {
        return false;
    };
    wait_bounded(&mut child, limit)
}

fn wait_bounded(child: &mut Child, limit: Duration) -> bool {
    let t0 = Instant::now();
    while t0.elapsed() < limit {
        match child.try_wait() {
            Ok(Some(s)) => return s.success(),
            Ok(None) => std::thread::sleep(Duration::from_millis(100)),
            Err(_) => return false,
        }
    }
    let _ = child.kill();
    let _ = child.wait();
    false
}

/// A loopback-only Ray head; dropping it runs `ray stop --force`.
struct RayHead {
    dashboard: String,
    temp: PathBuf,
}

impl RayHead {
    fn start(site: &Path) -> RayHead {
        let (gcs, dash) = (free_port(), free_port());
        // A short path: Ray's Unix sockets live under it (at most 107 bytes).
        let temp = std::env::temp_dir().join(format!("aviary-ray-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&temp);
        std::fs::create_dir_all(&temp).unwrap();
        let head = RayHead {
            dashboard: format!("127.0.0.1:{dash}"),
            temp: temp.clone(),
        };
        let mut cmd = Command::new(program("ray"));
        cmd.args(["start", "--head", "--node-ip-address=127.0.0.1"])
            .arg(format!("--port={gcs}"))
            .args(["--dashboard-host=127.0.0.1", "--include-dashboard=true"])
            .arg(format!("--dashboard-port={dash}"))
            // Logical CPUs for the learner and two rollout actors (the machine has 2 cores).
            .args(["--num-cpus=3", "--num-gpus=0", "--disable-usage-stats"])
            .arg(format!("--object-store-memory={}", 256u64 << 20))
            .arg(format!("--temp-dir={}", temp.display()));
        ray_env(&mut cmd, site);
        assert!(
            run_bounded(cmd, Duration::from_secs(120)),
            "ray start --head failed"
        );
        // The Jobs API answers once the dashboard is up.
        let t0 = Instant::now();
        while aviary_server::client::request(&head.dashboard, "GET", "/api/jobs/", None, &[], None)
            .map_or(true, |r| r.status != 200)
        {
            assert!(
                t0.elapsed() < Duration::from_secs(60),
                "the Ray dashboard at {} never answered",
                head.dashboard
            );
            std::thread::sleep(Duration::from_millis(250));
        }
        head
    }

    /// `GET /api/jobs/{id}` of the Jobs API: status word, or `None` for no such job.
    fn status(&self, id: &str) -> Option<String> {
        let r = request(
            &self.dashboard,
            "GET",
            &format!("/api/jobs/{id}"),
            None,
            &[],
            None,
        );
        (r.status == 200).then(|| r.json()["status"].as_str().unwrap_or("").to_string())
    }

    /// Ray jobs submitted with `submission_id` `id`.
    fn submissions(&self, id: &str) -> usize {
        let r = request(&self.dashboard, "GET", "/api/jobs/", None, &[], None);
        r.json()
            .as_array()
            .map_or(0, |a| a.iter().filter(|j| j["submission_id"] == id).count())
    }
}

impl Drop for RayHead {
    fn drop(&mut self) {
        let mut cmd = Command::new(program("ray"));
        cmd.args(["stop", "--force"]);
        if !run_bounded(cmd, Duration::from_secs(60)) {
            eprintln!("ray stop --force did not finish cleanly");
        }
        let _ = std::fs::remove_dir_all(&self.temp);
    }
}

/// The environment of the Ray head and so of every Ray worker: the package, and Ray kept on
/// loopback (without `RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0`, Ray replaces 127.0.0.1 by the
/// machine's reachable address and listens on every interface).
fn ray_env(cmd: &mut Command, site: &Path) {
    cmd.env("PYTHONPATH", site)
        .env("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
        .env("RAY_USAGE_STATS_ENABLED", "0")
        .env("RAY_memory_monitor_refresh_ms", "0");
    if let Some(bin) = python().parent() {
        // The `ray` and `python` the head's workers start.
        let path = std::env::var("PATH").unwrap_or_default();
        cmd.env("PATH", format!("{}:{path}", bin.display()));
    }
}

/// A DAgger job small enough for CI with a DAgger stage long enough for rounds of both
/// rollout actors to reach the learner.
fn spec(id: &str) -> String {
    serde_json::json!({
        "kind": "orchard-dagger", "seed": 3, "job_id": id,
        "executor": "ray", "ray": {"rollout_actors": 2, "actor_cpus": 1},
        "config": {
            "teacher": {"episodes": 8, "batch": 8},
            "segmenter": {"steps": 10},
            "student": {"steps": 20, "checkpoint_every": 10},
            "dagger": {"learner_steps": 300, "episodes_per_round": 2, "publish_every": 10},
            "eval": {"head_on": 1, "hidden": 1, "no_fruit": 0, "per_occlusion_bin": 0, "batch": 2}
        }
    })
    .to_string()
}

fn logs(server: &Server, id: &str) -> String {
    String::from_utf8_lossy(
        &server
            .request("GET", &format!("/v1/jobs/{id}/logs"), None)
            .body,
    )
    .into_owned()
}

fn state(server: &Server, id: &str) -> String {
    server
        .request("GET", &format!("/v1/jobs/{id}"), None)
        .json()["state"]
        .as_str()
        .unwrap_or("")
        .to_string()
}

/// Waits up to `limit` for `ok`, failing with the job's log.
fn wait_for(server: &Server, id: &str, limit: Duration, what: &str, mut ok: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !ok() {
        assert!(
            t0.elapsed() < limit,
            "{what} within {} s; state {}, log:\n{}",
            limit.as_secs(),
            state(server, id),
            logs(server, id)
        );
        std::thread::sleep(Duration::from_millis(250));
    }
}

#[test]
fn a_ray_job_survives_a_server_restart_and_a_cancel_stops_its_ray_job() {
    let root = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("ray-executor");
    let site = assemble_package(&root.join("site"));
    let ray = RayHead::start(&site);
    let data = root.join("server-data");
    let _ = std::fs::remove_dir_all(&data);
    let py = python();
    let extra = [
        "--ray-address",
        &format!("http://{}", ray.dashboard),
        "--ray-python",
        py.to_str().unwrap(),
    ];
    let extra: Vec<&str> = extra.iter().map(|s| &**s).collect();
    let mut server = Server::start(&data, "ray-tests", &extra);
    let addr = server.addr.clone();

    // Only orchard kinds run on Ray; the error names the field.
    let r = server.request(
        "POST",
        "/v1/jobs",
        Some(r#"{"kind": "rollout", "executor": "ray"}"#),
    );
    assert_eq!(r.status, 422, "{:?}", r.json());
    assert_eq!(r.json()["field"], "executor");

    // 1. A job that DAgger-trains on Ray; the server dies mid-job and comes back.
    let id = "ray-restart";
    let r = server.request("POST", "/v1/jobs", Some(&spec(id)));
    assert_eq!(r.status, 201, "{:?}", r.json());
    wait_for(
        &server,
        id,
        Duration::from_secs(240),
        "no DAgger round",
        || logs(&server, id).contains("dagger round"),
    );
    server.kill();
    assert_eq!(ray.status(id).as_deref(), Some("RUNNING"));
    std::thread::sleep(Duration::from_secs(2));
    let server = Server::start_at(&addr, &data, "ray-tests", &extra);
    wait_for(
        &server,
        id,
        Duration::from_secs(300),
        "the job did not succeed",
        || state(&server, id) == "succeeded",
    );
    let log = logs(&server, id);
    assert!(log.contains("re-attached to Ray job ray-restart"), "{log}");
    assert_eq!(ray.submissions(id), 1, "the restart must not resubmit");
    assert_eq!(ray.status(id).as_deref(), Some("SUCCEEDED"));
    // Both rollout actors flew rounds that reached the learner.
    let summary = log
        .lines()
        .find(|l| l.contains("DAgger rounds flown by 2 rollout actor(s)"))
        .unwrap_or_else(|| panic!("no rollout summary in\n{log}"));
    let counts: Vec<u64> = summary
        .split_once("actor(s) (")
        .and_then(|(_, c)| c.split_once(')').map(|(c, _)| c))
        .map(|c| c.split(", ").filter_map(|n| n.parse().ok()).collect())
        .unwrap_or_default();
    assert!(
        counts.len() == 2 && counts.iter().all(|&n| n > 0),
        "{summary}"
    );
    let rounds = log
        .lines()
        .filter(|l| l.contains("] dagger round "))
        .count();
    assert!(rounds >= 2, "{rounds} rounds reached the learner:\n{log}");

    // What a local job has: checkpoints, metrics, the result, MCAP episode logs.
    let ckpts = server
        .request("GET", &format!("/v1/jobs/{id}/checkpoints"), None)
        .json();
    let names: Vec<&str> = ckpts
        .as_array()
        .map(|a| a.iter().filter_map(|c| c["name"].as_str()).collect())
        .unwrap_or_default();
    assert!(names.contains(&"segmenter"), "{names:?}");
    assert!(
        names.iter().any(|n| n.starts_with("student-step-")),
        "{names:?}"
    );
    let m = server
        .request(
            "GET",
            &format!("/v1/jobs/{id}/metrics?name=eval/success_overall"),
            None,
        )
        .json();
    assert_eq!(m["points"].as_array().map(Vec::len), Some(1), "{m}");
    let eps = server
        .request("GET", &format!("/v1/jobs/{id}/episodes"), None)
        .json();
    assert_eq!(eps["episodes"].as_array().map(Vec::len), Some(2), "{eps}");
    let mcap = server.request("GET", &format!("/v1/jobs/{id}/episodes/0"), None);
    assert_eq!(mcap.status, 200);
    assert!(mcap.body.starts_with(b"\x89MCAP0\r\n"));
    let (_, events) = aviary_tests::server::follow_sse(
        &server.addr,
        &format!("/v1/jobs/{id}/events"),
        &server.token,
        None,
        |_| false,
    );
    assert!(
        events.iter().any(|e| e.data["type"] == "result"),
        "no result event"
    );

    // 2. Cancelling a Ray job stops it on the cluster.
    let id = "ray-cancel";
    let r = server.request("POST", "/v1/jobs", Some(&spec(id)));
    assert_eq!(r.status, 201, "{:?}", r.json());
    wait_for(
        &server,
        id,
        Duration::from_secs(120),
        "the Ray job did not run",
        || ray.status(id).as_deref() == Some("RUNNING") && logs(&server, id).contains("teacher:"),
    );
    assert_eq!(
        server
            .request("POST", &format!("/v1/jobs/{id}/cancel"), None)
            .status,
        200
    );
    wait_for(
        &server,
        id,
        Duration::from_secs(90),
        "the job was not cancelled",
        || state(&server, id) == "cancelled",
    );
    assert_eq!(ray.status(id).as_deref(), Some("STOPPED"));
}
