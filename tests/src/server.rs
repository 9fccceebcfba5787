//! Driving a real `aviary serve` process: start it on port 0 with a data directory, and a
//! minimal HTTP/1.1 client (requests, chunked bodies, Server-Sent Events) over std sockets,
//! so the tests see exactly the bytes a client would.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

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
        let mut child = Command::new(aviary_bin())
            .args(["serve", "--addr", "127.0.0.1:0", "--data-dir"])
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

    /// Kills the process (SIGKILL).
    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.kill();
    }
}

/// An HTTP response.
#[derive(Debug, Clone)]
pub struct Response {
    /// Status code.
    pub status: u16,
    /// Headers, names lower-cased.
    pub headers: Vec<(String, String)>,
    /// Body (de-chunked).
    pub body: Vec<u8>,
}

impl Response {
    /// The body as JSON.
    pub fn json(&self) -> serde_json::Value {
        serde_json::from_slice(&self.body)
            .unwrap_or_else(|e| panic!("not JSON ({e}): {}", String::from_utf8_lossy(&self.body)))
    }

    /// A header's value.
    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_str())
    }
}

fn connect(addr: &str) -> TcpStream {
    let s = TcpStream::connect(addr).expect("connect");
    s.set_read_timeout(Some(Duration::from_secs(600))).ok();
    s
}

fn write_request(
    s: &mut TcpStream,
    method: &str,
    path: &str,
    token: Option<&str>,
    headers: &[(&str, &str)],
    body: Option<&[u8]>,
) {
    let mut req = format!("{method} {path} HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n");
    if let Some(t) = token {
        req.push_str(&format!("Authorization: Bearer {t}\r\n"));
    }
    for (k, v) in headers {
        req.push_str(&format!("{k}: {v}\r\n"));
    }
    if let Some(b) = body {
        req.push_str(&format!(
            "Content-Type: application/json\r\nContent-Length: {}\r\n",
            b.len()
        ));
    }
    req.push_str("\r\n");
    s.write_all(req.as_bytes()).expect("write");
    if let Some(b) = body {
        // The server may answer (413) before reading everything; ignore a reset here.
        let _ = s.write_all(b);
    }
}

fn read_head(r: &mut BufReader<TcpStream>) -> (u16, Vec<(String, String)>) {
    let mut line = String::new();
    r.read_line(&mut line).expect("status line");
    let status = line
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or_else(|| panic!("bad status line {line:?}"));
    let mut headers = Vec::new();
    loop {
        let mut h = String::new();
        r.read_line(&mut h).expect("header");
        let h = h.trim_end();
        if h.is_empty() {
            break;
        }
        if let Some((k, v)) = h.split_once(':') {
            headers.push((k.trim().to_ascii_lowercase(), v.trim().to_string()));
        }
    }
    (status, headers)
}

/// Reads a chunked body, calling `on_chunk` with each chunk as it arrives.
fn read_chunked(r: &mut BufReader<TcpStream>, mut on_chunk: impl FnMut(&[u8]) -> bool) {
    loop {
        let mut size = String::new();
        if r.read_line(&mut size).unwrap_or(0) == 0 {
            return;
        }
        let n =
            usize::from_str_radix(size.trim().split(';').next().unwrap_or("0"), 16).unwrap_or(0);
        if n == 0 {
            return;
        }
        let mut buf = vec![0u8; n];
        if r.read_exact(&mut buf).is_err() {
            return;
        }
        let mut crlf = [0u8; 2];
        let _ = r.read_exact(&mut crlf);
        if !on_chunk(&buf) {
            return;
        }
    }
}

/// One request on a fresh connection.
pub fn request(
    addr: &str,
    method: &str,
    path: &str,
    token: Option<&str>,
    headers: &[(&str, &str)],
    body: Option<&[u8]>,
) -> Response {
    let mut s = connect(addr);
    write_request(&mut s, method, path, token, headers, body);
    let mut r = BufReader::new(s);
    let (status, headers) = read_head(&mut r);
    let mut body = Vec::new();
    let chunked = headers
        .iter()
        .any(|(k, v)| k == "transfer-encoding" && v.contains("chunked"));
    if chunked {
        read_chunked(&mut r, |c| {
            body.extend_from_slice(c);
            true
        });
    } else {
        let _ = r.read_to_end(&mut body);
    }
    Response {
        status,
        headers,
        body,
    }
}

/// One Server-Sent Event.
#[derive(Debug, Clone)]
pub struct SseEvent {
    /// `id:`.
    pub id: Option<u64>,
    /// `data:` parsed as JSON.
    pub data: serde_json::Value,
}

/// Follows an SSE stream until the server ends it (or `stop` says so), returning every event.
pub fn follow_sse(
    addr: &str,
    path: &str,
    token: &str,
    last_event_id: Option<u64>,
    mut stop: impl FnMut(&SseEvent) -> bool,
) -> (u16, Vec<SseEvent>) {
    let mut s = connect(addr);
    let lei = last_event_id.map(|v| v.to_string());
    let mut hs = vec![("Accept", "text/event-stream")];
    if let Some(v) = &lei {
        hs.push(("Last-Event-ID", v.as_str()));
    }
    write_request(&mut s, "GET", path, Some(token), &hs, None);
    let mut r = BufReader::new(s);
    let (status, headers) = read_head(&mut r);
    let mut events = Vec::new();
    if status != 200 {
        return (status, events);
    }
    assert!(
        headers
            .iter()
            .any(|(k, v)| k == "content-type" && v.starts_with("text/event-stream"))
    );
    let mut pending = String::new();
    let (mut id, mut data) = (None, String::new());
    read_chunked(&mut r, |chunk| {
        pending.push_str(&String::from_utf8_lossy(chunk));
        while let Some(pos) = pending.find('\n') {
            let line: String = pending.drain(..=pos).collect();
            let line = line.trim_end_matches(['\r', '\n']);
            if line.is_empty() {
                if !data.is_empty() {
                    let ev = SseEvent {
                        id,
                        data: serde_json::from_str(&data)
                            .unwrap_or(serde_json::Value::String(data.clone())),
                    };
                    let done = stop(&ev);
                    events.push(ev);
                    if done {
                        return false;
                    }
                }
                id = None;
                data.clear();
            } else if let Some(v) = line.strip_prefix("id:") {
                id = v.trim().parse().ok();
            } else if let Some(v) = line.strip_prefix("data:") {
                data.push_str(v.trim_start());
            }
        }
        true
    });
    (status, events)
}
