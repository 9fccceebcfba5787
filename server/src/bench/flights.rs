//! `aviary bench flights`: live flights' latency and what they cost a training job.
//!
//! Starts `aviary serve` (this binary, `--max-running 2`), trains the toy PVN2 preset
//! (`examples/jobs/pvn2-toy.json`, built in) as the policy to fly, then:
//! 1. flies `flights` generated instructions at each pace, one after another, timing from the
//!    `POST` to the first decision's arrival at the client, and each decision's latency: at
//!    real time, how late it arrives against its due time (the flight's first decision plus
//!    its sim time); at full speed, the gap since the previous decision;
//! 2. trains the toy preset alone and while two real-time flights fly back to back for its
//!    whole run, alternately `training_rounds` times; the slowdown is the mean wall time
//!    beside flights over the mean alone, minus one.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use serde::Serialize;

use super::{BenchError, ServerProcess, TOKEN, blocking, err, percentile, start_server};

/// The toy PVN2 preset (the web UI's and the tests' too).
const TOY: &str = include_str!("../../../examples/jobs/pvn2-toy.json");

/// What to measure.
#[derive(Debug, Clone)]
pub struct FlightBenchOptions {
    /// Flights per pace.
    pub flights: usize,
    /// Decisions per real-time flight (each takes half a second).
    pub real_time_actions: u32,
    /// Training runs alone and beside flights, alternately (each pair about two minutes).
    pub training_rounds: usize,
}

/// Latencies at one pace, milliseconds.
#[derive(Debug, Clone, Serialize)]
pub struct PaceReport {
    /// Flights flown.
    pub flights: usize,
    /// Decisions received.
    pub decisions: usize,
    /// `POST /v1/flights` to the first decision event, median.
    pub first_event_p50_ms: f64,
    /// Its 99th percentile.
    pub first_event_p99_ms: f64,
    /// The largest.
    pub first_event_max_ms: f64,
    /// Per-decision latency, median (real time: arrival against the due time, the first
    /// decision's arrival plus the sim time since, negative when early; max speed: the gap
    /// between decisions, i.e. what one decision costs the server).
    pub decision_p50_ms: f64,
    /// Its 99th percentile.
    pub decision_p99_ms: f64,
}

/// Results (`aviary bench flights --json`).
#[derive(Debug, Clone, Serialize)]
pub struct FlightBenchReport {
    /// Real-time flights.
    pub real_time: PaceReport,
    /// Full-speed flights.
    pub max_speed: PaceReport,
    /// The toy PVN2 training run alone, mean seconds.
    pub training_alone_s: f64,
    /// The same run while two real-time flights fly, mean seconds.
    pub training_with_flights_s: f64,
    /// Each run alone, seconds.
    pub training_alone_runs_s: Vec<f64>,
    /// Each run beside flights, seconds.
    pub training_with_flights_runs_s: Vec<f64>,
    /// Flights flown during that run.
    pub flights_during_training: usize,
    /// `training_with_flights_s / training_alone_s - 1`.
    pub training_slowdown: f64,
}

fn toy_spec(job_id: &str, seed: u64) -> Result<Vec<u8>, BenchError> {
    let mut spec: serde_json::Value = serde_json::from_str(TOY).map_err(err)?;
    spec["job_id"] = job_id.into();
    spec["seed"] = seed.into();
    serde_json::to_vec(&spec).map_err(err)
}

/// Trains job `id` to its end; returns its running time (started to finished), seconds.
fn train(server: &ServerProcess, id: &str, seed: u64) -> Result<f64, BenchError> {
    let r = blocking(&server.addr, "POST", "/v1/jobs", Some(&toy_spec(id, seed)?))?;
    if r.status != 201 {
        return Err(err(format!("submitting {id}: HTTP {}", r.status)));
    }
    loop {
        let j = blocking(&server.addr, "GET", &format!("/v1/jobs/{id}"), None)?.json();
        match j["state"].as_str() {
            Some("succeeded") => {
                let (a, b) = (j["started_at"].as_f64(), j["finished_at"].as_f64());
                return match (a, b) {
                    (Some(a), Some(b)) => Ok(b - a),
                    _ => Err(err(format!("{id} has no start or finish time"))),
                };
            }
            Some("failed" | "cancelled") => {
                return Err(err(format!("{id} ended {}: {}", j["state"], j["error"])));
            }
            _ => std::thread::sleep(Duration::from_millis(200)),
        }
    }
}

/// One flight's timings: POST to first decision, and per-decision latencies, milliseconds.
fn fly(
    addr: &str,
    job: &str,
    seed: u64,
    speed: &str,
    max_actions: u32,
) -> Result<(f64, Vec<f64>), BenchError> {
    let body = serde_json::json!({
        "job": job, "layout_seed": seed, "instruction_from": "generated",
        "speed": speed, "max_actions": max_actions,
    });
    let t0 = Instant::now();
    let r = blocking(
        addr,
        "POST",
        "/v1/flights",
        Some(body.to_string().as_bytes()),
    )?;
    if r.status != 201 {
        return Err(err(format!(
            "POST /v1/flights: HTTP {}: {}",
            r.status,
            String::from_utf8_lossy(&r.body)
        )));
    }
    let id = r.json()["id"].as_str().unwrap_or_default().to_string();
    let mut first: Option<(Instant, f64)> = None;
    let mut last: Option<Instant> = None;
    let mut first_ms = f64::NAN;
    let mut latencies = Vec::new();
    crate::client::follow_sse(
        addr,
        &format!("/v1/flights/{id}/events"),
        TOKEN,
        None,
        |ev| {
            if ev.data["type"] != "decision" {
                return false;
            }
            let now = Instant::now();
            let t = ev.data["t"].as_f64().unwrap_or(0.0);
            match first {
                None => {
                    first_ms = (now - t0).as_secs_f64() * 1e3;
                    first = Some((now, t));
                }
                Some((at, t_first)) => {
                    latencies.push(if speed == "max" {
                        last.map_or(0.0, |l| (now - l).as_secs_f64() * 1e3)
                    } else {
                        // Signed: a decision can arrive a little before its due time as
                        // the client reckons it (its clock starts at the first arrival).
                        let since_first = (now - at).as_secs_f64();
                        (since_first - (t - t_first).max(0.0)) * 1e3
                    });
                }
            }
            last = Some(now);
            false
        },
    )
    .map_err(err)?;
    Ok((first_ms, latencies))
}

fn pace(
    server: &ServerProcess,
    job: &str,
    speed: &str,
    o: &FlightBenchOptions,
) -> Result<PaceReport, BenchError> {
    let (mut firsts, mut all) = (Vec::new(), Vec::new());
    for k in 0..o.flights {
        let actions = if speed == "max" {
            1000
        } else {
            o.real_time_actions
        };
        let (first, lat) = fly(&server.addr, job, 100 + k as u64, speed, actions)?;
        firsts.push(first);
        all.extend(lat);
    }
    firsts.sort_by(f64::total_cmp);
    all.sort_by(f64::total_cmp);
    Ok(PaceReport {
        flights: firsts.len(),
        decisions: all.len() + firsts.len(),
        first_event_p50_ms: percentile(&firsts, 50.0),
        first_event_p99_ms: percentile(&firsts, 99.0),
        first_event_max_ms: firsts.last().copied().unwrap_or(f64::NAN),
        decision_p50_ms: percentile(&all, 50.0),
        decision_p99_ms: percentile(&all, 99.0),
    })
}

/// Runs the benchmark.
pub fn bench_flights(o: &FlightBenchOptions) -> Result<FlightBenchReport, BenchError> {
    let server = start_server(&["--max-running", "2", "--max-flights", "2"])?;
    train(&server, "policy", 1)?;
    let real_time = pace(&server, "policy", "real-time", o)?;
    let max_speed = pace(&server, "policy", "max", o)?;
    // Alone and with flights, alternately, so that the VM's drift between runs falls on both.
    let (mut alone, mut with, mut flown) = (Vec::new(), Vec::new(), 0usize);
    for round in 0..o.training_rounds {
        alone.push(train(&server, &format!("alone-{round}"), 2)?);
        let (t, n) = train_beside_flights(&server, &format!("with-flights-{round}"))?;
        with.push(t);
        flown += n;
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let (alone_s, with_s) = (mean(&alone), mean(&with));
    Ok(FlightBenchReport {
        real_time,
        max_speed,
        training_alone_s: alone_s,
        training_with_flights_s: with_s,
        training_alone_runs_s: alone,
        training_with_flights_runs_s: with,
        flights_during_training: flown,
        training_slowdown: with_s / alone_s - 1.0,
    })
}

/// Trains job `id` while two real-time flights fly back to back; returns its running time
/// and the flights flown.
fn train_beside_flights(server: &ServerProcess, id: &str) -> Result<(f64, usize), BenchError> {
    let stop = Arc::new(AtomicBool::new(false));
    let loops: Vec<_> = (0..2u64)
        .map(|k| {
            let (stop, addr) = (stop.clone(), server.addr.clone());
            std::thread::spawn(move || {
                let mut n = 0usize;
                while !stop.load(Ordering::Relaxed) {
                    if fly(&addr, "policy", 200 + k * 1000 + n as u64, "real-time", 40).is_err() {
                        std::thread::sleep(Duration::from_millis(200));
                    }
                    n += 1;
                }
                n
            })
        })
        .collect();
    let t = train(server, id, 2);
    stop.store(true, Ordering::Relaxed);
    let flown = loops.into_iter().map(|h| h.join().unwrap_or(0)).sum();
    Ok((t?, flown))
}
