//! Driving a real `aviary serve` process: started on port 0 with a data directory, talked
//! to with the server crate's own minimal HTTP client, so the tests see exactly the bytes a
//! client would.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

pub use aviary_server::client::{Response, SseEvent};

/// One request (panics on connection errors: tests only).
pub fn request(
    addr: &str,
    method: &str,
    path: &str,
    token: Option<&str>,
    headers: &[(&str, &str)],
    body: Option<&[u8]>,
) -> Response {
    aviary_server::client::request(addr, method, path, token, headers, body)
        .unwrap_or_else(|e| panic!("{method} {path}: {e}"))
}

/// One request without a token; `None` when the connection fails (e.g. nothing listens yet).
pub fn try_request(addr: &str, method: &str, path: &str, body: Option<&[u8]>) -> Option<Response> {
    aviary_server::client::request(addr, method, path, None, &[], body).ok()
}

/// Follows an SSE stream to its end (panics on connection errors: tests only).
pub fn follow_sse(
    addr: &str,
    path: &str,
    token: &str,
    last_event_id: Option<u64>,
    stop: impl FnMut(&SseEvent) -> bool,
) -> (u16, Vec<SseEvent>) {
    aviary_server::client::follow_sse(addr, path, token, last_event_id, stop)
        .unwrap_or_else(|e| panic!("GET {path}: {e}"))
}

/// The `aviary` binary cargo built for this test run.
pub fn aviary_bin() -> PathBuf {
    let exe = std::env::current_exe().unwrap_or_default();
    // target/<profile>/deps/<test> -> target/<profile>/aviary
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .map(Path::to_path_buf)
        .unwrap_or_default();
    let bin = dir.join("aviary");
    assert!(
        bin.exists(),
        "{} is missing: run the tests with `cargo test --workspace` (it builds the binary)",
        bin.display()
    );
    bin
}

/// A running server.
pub struct Server {
    /// The process.
    pub child: Child,
    /// `127.0.0.1:<port>`.
    pub addr: String,
    /// The bearer token.
    pub token: String,
}

impl Server {
    /// Starts `aviary serve` on port 0 over `data_dir` with `token` and `extra` arguments.
    pub fn start(data_dir: &Path, token: &str, extra: &[&str]) -> Server {
        Self::start_at("127.0.0.1:0", data_dir, token, extra)
    }

    /// [`Server::start`] on `addr` (a restart on the port an earlier server had).
    pub fn start_at(addr: &str, data_dir: &Path, token: &str, extra: &[&str]) -> Server {
        let mut child = Command::new(aviary_bin())
            .args(["serve", "--addr", addr, "--data-dir"])
            .arg(data_dir)
            .args(["--token", token])
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("aviary serve starts");
        let stdout = child.stdout.take().expect("stdout");
        let mut lines = BufReader::new(stdout).lines();
        let first = lines.next().and_then(Result::ok).unwrap_or_default();
        let addr = first
            .strip_prefix("aviary: listening on http://")
            .and_then(|s| s.strip_suffix('/'))
            .unwrap_or_else(|| panic!("unexpected first line {first:?}"))
            .to_string();
        // Keep draining stdout so the server never blocks on a full pipe.
        std::thread::spawn(move || for _ in lines {});
        Server {
            child,
            addr,
            token: token.to_string(),
        }
    }

    /// A request with the server's token; returns status, headers (lower-case names) and body.
    pub fn request(&self, method: &str, path: &str, body: Option<&str>) -> Response {
        request(
            &self.addr,
            method,
            path,
            Some(&self.token),
            &[],
            body.map(str::as_bytes),
        )
    }

    /// Submits `spec`, follows the job's events to its end and checks that it went
    /// `queued -> running -> succeeded`; returns the events. Panics otherwise (test helper).
    pub fn run_job(&self, spec: &serde_json::Value) -> Vec<SseEvent> {
        let r = self.request("POST", "/v1/jobs", Some(&spec.to_string()));
        assert_eq!(r.status, 201, "{}", String::from_utf8_lossy(&r.body));
        let id = r.json()["id"].as_str().unwrap_or_default().to_string();
        let (status, events) = follow_sse(
            &self.addr,
            &format!("/v1/jobs/{id}/events"),
            &self.token,
            None,
            |_| false,
        );
        assert_eq!(status, 200);
        let states: Vec<&str> = events
            .iter()
            .filter(|e| e.data["type"] == "state")
            .filter_map(|e| e.data["state"].as_str())
            .collect();
        assert_eq!(states, ["queued", "running", "succeeded"], "{events:?}");
        events
    }

    /// Kills the process (SIGKILL).
    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The report of a job's `result` event. Panics without one (test helper).
pub fn result_report(events: &[SseEvent]) -> serde_json::Value {
    events
        .iter()
        .find(|e| e.data["type"] == "result")
        .map(|e| e.data["report"].clone())
        .unwrap_or_else(|| panic!("no result event in {events:?}"))
}

impl Drop for Server {
    fn drop(&mut self) {
        self.kill();
    }
}
