//! `aviary bench server`: the API under load while a training job runs.
//!
//! Starts `aviary serve` (this same binary) as a child process on 127.0.0.1 port 0 with a
//! temporary data directory, submits an orchard training job, and once it trains:
//! 1. sends `GET /v1/jobs` open-loop at a fixed rate over keep-alive connections; each
//!    latency is measured from the request's *scheduled* send time, so a stalled server is
//!    charged for the requests it delayed (no coordinated omission);
//! 2. opens many SSE subscribers on the job's event stream, lets the job run, cancels it,
//!    and checks that every subscriber received every event id from 1 to the terminal state
//!    with none missing or repeated.

use std::time::{Duration, Instant};

use serde::Serialize;

use super::{BenchError, TOKEN, blocking, err, percentile, start_server};
use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader as TokioBufReader};
use tokio::net::TcpStream;

/// What to measure.
#[derive(Debug, Clone)]
pub struct ServerBenchOptions {
    /// Requests per second of the latency phase.
    pub rate: f64,
    /// Seconds of the latency phase.
    pub seconds: f64,
    /// Keep-alive connections the requests are spread over.
    pub connections: usize,
    /// SSE subscribers on the training job.
    pub subscribers: usize,
    /// Seconds the subscribers follow the running job before it is cancelled.
    pub sse_seconds: f64,
}

impl Default for ServerBenchOptions {
    fn default() -> Self {
        Self {
            rate: 1000.0,
            seconds: 10.0,
            connections: 32,
            subscribers: 500,
            sse_seconds: 10.0,
        }
    }
}

/// Results (`aviary bench server --json`).
#[derive(Debug, Clone, Serialize)]
pub struct ServerBenchReport {
    /// Requested rate, requests/s.
    pub target_rate: f64,
    /// Achieved rate, requests/s.
    pub achieved_rate: f64,
    /// Requests answered 200.
    pub requests_ok: u64,
    /// Requests that failed or answered otherwise.
    pub requests_failed: u64,
    /// Latency percentiles of `GET /v1/jobs`, milliseconds.
    pub list_jobs_p50_ms: f64,
    /// 90th percentile, milliseconds.
    pub list_jobs_p90_ms: f64,
    /// 99th percentile, milliseconds.
    pub list_jobs_p99_ms: f64,
    /// Largest, milliseconds.
    pub list_jobs_max_ms: f64,
    /// The training job's state during the latency phase.
    pub job_state_during_load: String,
    /// SSE subscribers that connected.
    pub sse_subscribers: usize,
    /// Events the job stored (the terminal state's id).
    pub sse_events_expected: u64,
    /// Events missing or out of order, summed over subscribers (0 = none dropped).
    pub sse_events_dropped: u64,
    /// Subscribers whose stream ended with the terminal state.
    pub sse_streams_completed: usize,
    /// Training samples/s of the job while under load (from `/metrics`).
    pub train_samples_per_s: f64,
    /// Seconds from `POST .../cancel` to the job's `cancelled` state (polled every 10 ms).
    pub cancel_to_cancelled_s: f64,
}

/// A keep-alive HTTP/1.1 connection answering `GET` requests with Content-Length bodies.
struct KeepAlive {
    r: TokioBufReader<TcpStream>,
    request: Vec<u8>,
}

impl KeepAlive {
    async fn connect(addr: &str, path: &str) -> std::io::Result<Self> {
        let s = TcpStream::connect(addr).await?;
        s.set_nodelay(true)?;
        let request = format!(
            "GET {path} HTTP/1.1\r\nHost: localhost\r\nAuthorization: Bearer {TOKEN}\r\n\r\n"
        )
        .into_bytes();
        Ok(Self {
            r: TokioBufReader::new(s),
            request,
        })
    }

    /// One request; returns the status.
    async fn get(&mut self) -> std::io::Result<u16> {
        self.r.get_mut().write_all(&self.request).await?;
        let mut line = String::new();
        self.r.read_line(&mut line).await?;
        let status: u16 = line
            .split_whitespace()
            .nth(1)
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| std::io::Error::other(format!("bad status line {line:?}")))?;
        let mut len = 0usize;
        loop {
            line.clear();
            self.r.read_line(&mut line).await?;
            let h = line.trim_end();
            if h.is_empty() {
                break;
            }
            if let Some((k, v)) = h.split_once(':')
                && k.eq_ignore_ascii_case("content-length")
            {
                len = v.trim().parse().unwrap_or(0);
            }
        }
        let mut body = vec![0u8; len];
        self.r.read_exact(&mut body).await?;
        Ok(status)
    }
}

/// Phase 1: open-loop requests; returns (latencies in ms, failures, elapsed seconds).
async fn latency_phase(addr: &str, o: &ServerBenchOptions) -> (Vec<f64>, u64, f64) {
    let n_total = (o.rate * o.seconds).round() as usize;
    let k = o.connections.max(1);
    let interval = Duration::from_secs_f64(1.0 / o.rate.max(1.0));
    let t0 = tokio::time::Instant::now() + Duration::from_millis(50);
    let mut tasks = Vec::new();
    for c in 0..k {
        let addr = addr.to_string();
        tasks.push(tokio::spawn(async move {
            let mut lat = Vec::new();
            let mut failed = 0u64;
            let mut conn = KeepAlive::connect(&addr, "/v1/jobs").await.ok();
            let mut i = c;
            while i < n_total {
                let due = t0 + interval * i as u32;
                tokio::time::sleep_until(due).await;
                let ok = match conn.as_mut() {
                    Some(cn) => matches!(cn.get().await, Ok(200)),
                    None => false,
                };
                if ok {
                    lat.push((tokio::time::Instant::now() - due).as_secs_f64() * 1e3);
                } else {
                    failed += 1;
                    conn = KeepAlive::connect(&addr, "/v1/jobs").await.ok();
                }
                i += k;
            }
            (lat, failed)
        }));
    }
    let mut all = Vec::with_capacity(n_total);
    let mut failed = 0;
    for t in tasks {
        if let Ok((l, f)) = t.await {
            all.extend(l);
            failed += f;
        }
    }
    let elapsed = (tokio::time::Instant::now() - t0).as_secs_f64();
    all.sort_by(f64::total_cmp);
    (all, failed, elapsed)
}

/// One SSE subscriber: the ids it received and whether the stream ended with a terminal state.
async fn subscriber(addr: String, path: String) -> std::io::Result<(Vec<u64>, bool)> {
    let mut s = TcpStream::connect(&addr).await?;
    let req = format!(
        "GET {path} HTTP/1.1\r\nHost: localhost\r\nAuthorization: Bearer {TOKEN}\r\nAccept: text/event-stream\r\nConnection: close\r\n\r\n"
    );
    s.write_all(req.as_bytes()).await?;
    let mut r = TokioBufReader::new(s);
    let mut ids = Vec::new();
    let mut terminal = false;
    let mut line = String::new();
    // Chunked framing is skipped line by line: SSE fields are recognised by their prefixes
    // (chunk-size lines are bare hex numbers and never start with "id:" or "data:").
    loop {
        line.clear();
        if r.read_line(&mut line).await? == 0 {
            break;
        }
        let l = line.trim_end();
        if let Some(v) = l.strip_prefix("id:") {
            if let Ok(id) = v.trim().parse() {
                ids.push(id);
            }
        } else if let Some(v) = l.strip_prefix("data:") {
            let d: serde_json::Value = serde_json::from_str(v.trim()).unwrap_or_default();
            if d["type"] == "state"
                && matches!(
                    d["state"].as_str(),
                    Some("succeeded" | "failed" | "cancelled")
                )
            {
                terminal = true;
            }
        }
    }
    Ok((ids, terminal))
}

fn prom_value(text: &str, name: &str) -> f64 {
    text.lines()
        .find_map(|l| l.strip_prefix(name)?.trim().parse().ok())
        .unwrap_or(0.0)
}

/// Runs the benchmark.
pub fn bench_server(o: &ServerBenchOptions) -> Result<ServerBenchReport, BenchError> {
    let server = start_server(&[])?;
    let addr = server.addr.clone();
    // A training job that keeps training through both phases (cancelled at the end).
    let spec = serde_json::json!({
        "kind": "orchard-imitation",
        "job_id": "bench-train",
        "seed": 11,
        "config": {
            "teacher": {"episodes": 16, "batch": 16},
            "segmenter": {"steps": 20},
            "student": {"steps": 1_000_000, "checkpoint_every": 1000},
            "eval": {"head_on": 1, "hidden": 1, "no_fruit": 0, "per_occlusion_bin": 0, "batch": 2}
        }
    })
    .to_string();
    let r = blocking(&addr, "POST", "/v1/jobs", Some(spec.as_bytes()))?;
    if r.status != 201 {
        return Err(err(format!(
            "submitting the training job: HTTP {}: {}",
            r.status,
            String::from_utf8_lossy(&r.body)
        )));
    }
    // Wait until the student trains (the busiest stage).
    let t0 = Instant::now();
    loop {
        let j = blocking(&addr, "GET", "/v1/jobs/bench-train", None)?.json();
        if j["state"] != "queued" && j["state"] != "running" {
            return Err(err(format!("the training job ended early: {j}")));
        }
        if j["stage"].as_str().is_some_and(|s| s.contains("student")) {
            break;
        }
        if t0.elapsed() > Duration::from_secs(600) {
            return Err(err(
                "the training job did not reach the student stage in 600 s",
            ));
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(err)?;
    let prom0 = blocking(&addr, "GET", "/metrics", None)?;
    let samples0 = prom_value(
        &String::from_utf8_lossy(&prom0.body),
        "aviary_train_samples_total",
    );
    let (lat, failed, elapsed) = rt.block_on(latency_phase(&addr, o));
    let prom1 = blocking(&addr, "GET", "/metrics", None)?;
    let samples1 = prom_value(
        &String::from_utf8_lossy(&prom1.body),
        "aviary_train_samples_total",
    );
    let state = blocking(&addr, "GET", "/v1/jobs/bench-train", None)?.json()["state"]
        .as_str()
        .unwrap_or("?")
        .to_string();

    // Phase 2: subscribers.
    let path = "/v1/jobs/bench-train/events".to_string();
    let subs: Vec<_> = (0..o.subscribers)
        .map(|_| rt.spawn(subscriber(addr.clone(), path.clone())))
        .collect();
    std::thread::sleep(Duration::from_secs_f64(o.sse_seconds));
    let t_cancel = Instant::now();
    let c = blocking(&addr, "POST", "/v1/jobs/bench-train/cancel", None)?;
    if c.status != 200 {
        return Err(err(format!("cancelling: HTTP {}", c.status)));
    }
    let cancel_to_cancelled_s = loop {
        let j = blocking(&addr, "GET", "/v1/jobs/bench-train", None)?.json();
        if j["state"] == "cancelled" {
            break t_cancel.elapsed().as_secs_f64();
        }
        if t_cancel.elapsed() > Duration::from_secs(60) {
            return Err(err(format!(
                "the job did not stop within 60 s of cancel: {j}"
            )));
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    let results: Vec<(Vec<u64>, bool)> = rt.block_on(async {
        let mut v = Vec::new();
        for s in subs {
            if let Ok(Ok(r)) = s.await {
                v.push(r);
            }
        }
        v
    });
    // The stored events: the terminal state is the last.
    let (_, stored) =
        crate::client::follow_sse(&addr, &path, TOKEN, None, |_| false).map_err(err)?;
    let expected = stored.last().and_then(|e| e.id).unwrap_or(0);
    let mut dropped = 0u64;
    let mut completed = 0usize;
    for (ids, terminal) in &results {
        let in_order = ids
            .iter()
            .enumerate()
            .filter(|(i, id)| **id == *i as u64 + 1)
            .count() as u64;
        dropped += expected.saturating_sub(in_order) + (ids.len() as u64).saturating_sub(in_order);
        completed += usize::from(*terminal);
    }
    dropped += (o.subscribers - results.len()) as u64 * expected;
    Ok(ServerBenchReport {
        target_rate: o.rate,
        achieved_rate: lat.len() as f64 / elapsed.max(1e-9),
        requests_ok: lat.len() as u64,
        requests_failed: failed,
        list_jobs_p50_ms: percentile(&lat, 50.0),
        list_jobs_p90_ms: percentile(&lat, 90.0),
        list_jobs_p99_ms: percentile(&lat, 99.0),
        list_jobs_max_ms: lat.last().copied().unwrap_or(f64::NAN),
        job_state_during_load: state,
        sse_subscribers: results.len(),
        sse_events_expected: expected,
        sse_events_dropped: dropped,
        sse_streams_completed: completed,
        train_samples_per_s: (samples1 - samples0) / elapsed.max(1e-9),
        cancel_to_cancelled_s,
    })
}
