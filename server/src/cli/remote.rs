//! The command-line client of a running server: `aviary submit FILE.json`, `aviary jobs`,
//! `aviary logs JOB [--follow]`, `aviary download JOB [--checkpoint NAME] [--episode N]`.
//!
//! The server is `--server` (or `AVIARY_SERVER`, default `http://127.0.0.1:8080`); the token is
//! `--token`, else `AVIARY_TOKEN`, else the `token` file of `--data-dir` (default
//! `./aviary-data`, where a local `aviary serve` keeps it).

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;

use aviary_server::client::{self, Response};

use super::UsageError;

/// Where the server is and how to sign in.
#[derive(Debug, Args, Clone)]
pub struct Connection {
    /// Server URL (default: AVIARY_SERVER, else http://127.0.0.1:8080).
    #[arg(long)]
    server: Option<String>,
    /// API token (default: AVIARY_TOKEN, else `<data-dir>/token`).
    #[arg(long)]
    token: Option<String>,
    /// Data directory of a local server, for its token file.
    #[arg(long, default_value = "./aviary-data")]
    data_dir: PathBuf,
}

impl Connection {
    /// `host:port` of the server.
    pub(super) fn addr(&self) -> Result<String, UsageError> {
        let url = self
            .server
            .clone()
            .or_else(|| std::env::var("AVIARY_SERVER").ok())
            .filter(|s| !s.is_empty())
            .unwrap_or_else(|| "http://127.0.0.1:8080".into());
        if url.starts_with("https://") {
            return Err(UsageError(
                "--server: https is not supported by the built-in client; use a tunnel or curl"
                    .into(),
            ));
        }
        let rest = url.strip_prefix("http://").unwrap_or(&url);
        let hostport = rest.split('/').next().unwrap_or_default();
        if hostport.is_empty() {
            return Err(UsageError(format!("--server: no host in {url:?}")));
        }
        Ok(if hostport.contains(':') {
            hostport.to_string()
        } else {
            format!("{hostport}:80")
        })
    }

    pub(super) fn token(&self) -> Result<String, UsageError> {
        if let Some(t) = self
            .token
            .clone()
            .or_else(|| std::env::var("AVIARY_TOKEN").ok())
            .filter(|t| !t.is_empty())
        {
            return Ok(t);
        }
        let path = self.data_dir.join("token");
        std::fs::read_to_string(&path)
            .map(|t| t.trim().to_string())
            .ok()
            .filter(|t| !t.is_empty())
            .ok_or_else(|| {
                UsageError(format!(
                    "--token: no token given, none in AVIARY_TOKEN and none readable at {}",
                    path.display()
                ))
            })
    }

    /// One request with the token.
    pub(super) fn request(
        &self,
        method: &str,
        path: &str,
        body: Option<&[u8]>,
    ) -> anyhow::Result<Response> {
        self.request_with(method, path, &[], body)
    }

    /// One request with the token and extra headers.
    pub(super) fn request_with(
        &self,
        method: &str,
        path: &str,
        headers: &[(&str, &str)],
        body: Option<&[u8]>,
    ) -> anyhow::Result<Response> {
        let addr = self.addr()?;
        let token = self.token()?;
        client::request(&addr, method, path, Some(&token), headers, body)
            .with_context(|| format!("{method} http://{addr}{path}"))
    }
}

/// Turns a non-2xx answer into an error that shows the server's JSON error (field and
/// message); 4xx answers are the user's to fix (exit code 2).
pub(super) fn check(r: Response, what: &str) -> anyhow::Result<Response> {
    if (200..300).contains(&r.status) {
        return Ok(r);
    }
    let v = r.json();
    let msg = match (v["field"].as_str(), v["message"].as_str()) {
        (Some(f), Some(m)) => format!("{f}: {m}"),
        (None, Some(m)) => m.to_string(),
        _ => String::from_utf8_lossy(&r.body).trim().to_string(),
    };
    let text = format!("{what}: HTTP {}: {msg}", r.status);
    if (400..500).contains(&r.status) {
        Err(UsageError(text).into())
    } else {
        Err(anyhow::anyhow!(text))
    }
}

/// A job id as it goes into a URL path (ids are `[A-Za-z0-9_-]`; anything else is refused
/// here rather than sent).
fn job_id(id: &str) -> Result<&str, UsageError> {
    if !id.is_empty()
        && id.len() <= 64
        && id
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_')
    {
        Ok(id)
    } else {
        Err(UsageError(format!(
            "JOB: {id:?} is not a job id (letters, digits, '-' and '_')"
        )))
    }
}

/// Arguments of `aviary submit`.
#[derive(Debug, Args)]
pub struct SubmitArgs {
    /// Job spec (JSON; see examples/jobs/).
    file: PathBuf,
    #[command(flatten)]
    conn: Connection,
}

/// Runs `aviary submit`: checks the spec against the registry of job kinds (as the server
/// will), then prints the job object the server answers.
pub fn submit(a: SubmitArgs) -> anyhow::Result<()> {
    let body = std::fs::read(&a.file)
        .map_err(|e| UsageError(format!("FILE: {}: {e}", a.file.display())))?;
    let value = serde_json::from_slice::<serde_json::Value>(&body)
        .map_err(|e| UsageError(format!("FILE: {}: not JSON: {e}", a.file.display())))?;
    aviary_server::jobs::kinds::parse_spec(&value)
        .map_err(|e| UsageError(format!("FILE: {}: {e}", a.file.display())))?;
    let r = check(a.conn.request("POST", "/v1/jobs", Some(&body))?, "submit")?;
    println!("{}", String::from_utf8_lossy(&r.body));
    Ok(())
}

/// Arguments of `aviary kinds`.
#[derive(Debug, Args)]
pub struct KindsArgs {
    /// Print JSON (`[{"kind", "start_from", "executors", "rollout", "summary"}]`) instead of
    /// a table.
    #[arg(long)]
    json: bool,
}

/// Runs `aviary kinds`: the registry of job kinds, as this build's server runs them.
pub fn kinds(a: KindsArgs) -> anyhow::Result<()> {
    use aviary_proto::jobs::StartFrom;
    let rows: Vec<serde_json::Value> = aviary_server::jobs::kinds::KINDS
        .iter()
        .map(|k| {
            let rules = k.rules();
            let start_from = match rules.start_from {
                StartFrom::Refused => "no",
                StartFrom::Optional => "optional",
                StartFrom::Required => "required",
            };
            let executors: &[&str] = if rules.ray {
                &["local", "ray"]
            } else {
                &["local"]
            };
            serde_json::json!({
                "kind": k.name(),
                "start_from": start_from,
                "executors": executors,
                "rollout": rules.rollout,
                "summary": k.summary(),
            })
        })
        .collect();
    if a.json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
        return Ok(());
    }
    println!(
        "{:<18} {:<10} {:<10}  SUMMARY",
        "KIND", "START", "EXECUTORS"
    );
    for r in &rows {
        let executors: Vec<&str> = r["executors"]
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(|e| e.as_str())
            .collect();
        println!(
            "{:<18} {:<10} {:<10}  {}",
            r["kind"].as_str().unwrap_or_default(),
            r["start_from"].as_str().unwrap_or_default(),
            executors.join(","),
            r["summary"].as_str().unwrap_or_default()
        );
    }
    Ok(())
}

/// Arguments of `aviary jobs`.
#[derive(Debug, Args)]
pub struct JobsArgs {
    /// Only jobs in this state (queued, running, succeeded, failed, cancelled).
    #[arg(long)]
    state: Option<String>,
    /// Most jobs to list.
    #[arg(long, default_value_t = 50)]
    limit: usize,
    /// Print the server's JSON instead of a table.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    conn: Connection,
}

/// Runs `aviary jobs`: a table of jobs, newest first.
pub fn jobs(a: JobsArgs) -> anyhow::Result<()> {
    let mut path = format!("/v1/jobs?limit={}", a.limit);
    if let Some(s) = &a.state {
        if aviary_proto::jobs::JobState::parse(s).is_none() {
            return Err(UsageError(format!(
                "--state: unknown state {s:?}; expected queued, running, succeeded, failed or cancelled"
            ))
            .into());
        }
        path.push_str(&format!("&state={s}"));
    }
    let r = check(a.conn.request("GET", &path, None)?, "jobs")?;
    if a.json {
        println!("{}", String::from_utf8_lossy(&r.body));
        return Ok(());
    }
    let list: aviary_proto::jobs::JobList =
        serde_json::from_slice(&r.body).context("the server's job list")?;
    println!(
        "{:<28} {:<18} {:<10} {:>8}  {:<14} {:>8}",
        "ID", "KIND", "STATE", "PROGRESS", "STAGE", "AGE"
    );
    let now = aviary_server::storage::now();
    for j in &list.jobs {
        println!(
            "{:<28} {:<18} {:<10} {:>7.0}%  {:<14} {:>8}",
            j.id,
            j.spec.kind.as_str(),
            j.state.as_str(),
            j.progress * 100.0,
            j.stage.as_deref().unwrap_or(""),
            age(now - j.created_at)
        );
        if let Some(e) = &j.error {
            println!("    error: {e}");
        }
    }
    if list.total > list.jobs.len() {
        println!(
            "({} of {} jobs; --limit for more)",
            list.jobs.len(),
            list.total
        );
    }
    Ok(())
}

fn age(s: f64) -> String {
    let s = s.max(0.0);
    if s < 120.0 {
        format!("{s:.0}s")
    } else if s < 7200.0 {
        format!("{:.0}m", s / 60.0)
    } else if s < 172_800.0 {
        format!("{:.0}h", s / 3600.0)
    } else {
        format!("{:.0}d", s / 86400.0)
    }
}

/// Arguments of `aviary logs`.
#[derive(Debug, Args)]
pub struct LogsArgs {
    /// Job id.
    job: String,
    /// Keep printing new lines (state changes, log lines, metrics) until the job ends.
    #[arg(long)]
    follow: bool,
    #[command(flatten)]
    conn: Connection,
}

/// One event of the SSE stream as a log line.
fn event_line(d: &serde_json::Value) -> Option<String> {
    let t = d["time"].as_f64().unwrap_or(0.0);
    match d["type"].as_str()? {
        "state" => Some(format!(
            "[{t:.3}] state {}{}",
            d["state"].as_str().unwrap_or("?"),
            d["error"]
                .as_str()
                .map(|e| format!(": {e}"))
                .unwrap_or_default()
        )),
        "log" => Some(format!("[{t:.3}] {}", d["line"].as_str().unwrap_or(""))),
        "metric" => Some(format!(
            "[{t:.3}] metric {} = {} (step {})",
            d["name"].as_str().unwrap_or("?"),
            d["value"],
            d["step"]
        )),
        "episode" => Some(format!("[{t:.3}] episode {}", d["summary"])),
        _ => None,
    }
}

/// Runs `aviary logs`: the job's text log, then (with `--follow`) its live events.
pub fn logs(a: LogsArgs) -> anyhow::Result<()> {
    let id = job_id(&a.job)?;
    if !a.follow {
        let r = check(
            a.conn
                .request("GET", &format!("/v1/jobs/{id}/logs"), None)?,
            "logs",
        )?;
        std::io::stdout().write_all(&r.body)?;
        return Ok(());
    }
    let addr = a.conn.addr()?;
    let token = a.conn.token()?;
    let path = format!("/v1/jobs/{id}/events");
    let mut out = std::io::stdout();
    let (status, _) = client::follow_sse(&addr, &path, &token, None, |ev| {
        if let Some(line) = event_line(&ev.data) {
            let _ = writeln!(out, "{line}");
            let _ = out.flush();
        }
        false
    })
    .with_context(|| format!("GET http://{addr}{path}"))?;
    if status != 200 {
        // Ask again without streaming to get the JSON error.
        check(a.conn.request("GET", &path, None)?, "logs")?;
    }
    Ok(())
}

/// Arguments of `aviary download`.
#[derive(Debug, Args)]
pub struct DownloadArgs {
    /// Job id.
    job: String,
    /// Checkpoint name (see the job's checkpoint list); default: the newest.
    #[arg(long, conflicts_with = "episode")]
    checkpoint: Option<String>,
    /// Episode number (0-based, from the job's episode list) instead of a checkpoint.
    #[arg(long)]
    episode: Option<usize>,
    /// Where to write: a directory for a checkpoint (default `./<job>-<name>/`), a file for an
    /// episode (default `./<job>-episode-<n>.<ext>`).
    #[arg(long)]
    out: Option<PathBuf>,
    #[command(flatten)]
    conn: Connection,
}

/// Runs `aviary download`: a checkpoint's files (weights and config) into a directory, or
/// one episode log into a file; prints what it wrote as JSON.
pub fn download(a: DownloadArgs) -> anyhow::Result<()> {
    let id = job_id(&a.job)?.to_string();
    if let Some(n) = a.episode {
        let list = check(
            a.conn
                .request("GET", &format!("/v1/jobs/{id}/episodes"), None)?,
            "episodes",
        )?
        .json();
        let file = list["episodes"]
            .as_array()
            .and_then(|l| l.iter().find(|e| e["n"].as_u64() == Some(n as u64)))
            .and_then(|e| e["file"].as_str())
            .ok_or_else(|| UsageError(format!("--episode: job {id} has no episode {n}")))?
            .to_string();
        let ext = Path::new(&file)
            .extension()
            .map_or("mcap".into(), |e| e.to_string_lossy().into_owned());
        let out = a
            .out
            .unwrap_or_else(|| PathBuf::from(format!("{id}-episode-{n}.{ext}")));
        let r = check(
            a.conn
                .request("GET", &format!("/v1/jobs/{id}/episodes/{n}"), None)?,
            "episode",
        )?;
        aviary_server::storage::write_atomic(&out, &r.body)?;
        println!(
            "{}",
            serde_json::json!({"job": id, "episode": n, "file": out, "bytes": r.body.len()})
        );
        return Ok(());
    }
    let list: Vec<aviary_proto::jobs::CheckpointInfo> = serde_json::from_slice(
        &check(
            a.conn
                .request("GET", &format!("/v1/jobs/{id}/checkpoints"), None)?,
            "checkpoints",
        )?
        .body,
    )
    .context("the server's checkpoint list")?;
    let info = match &a.checkpoint {
        Some(name) => list.iter().find(|c| &c.name == name).ok_or_else(|| {
            let names: Vec<&str> = list.iter().map(|c| c.name.as_str()).collect();
            UsageError(format!(
                "--checkpoint: job {id} has no checkpoint {name:?} (it has: {})",
                names.join(", ")
            ))
        })?,
        None => list
            .iter()
            .max_by(|a, b| a.created.total_cmp(&b.created).then(a.step.cmp(&b.step)))
            .ok_or_else(|| UsageError(format!("JOB: job {id} has no checkpoints yet")))?,
    };
    let dir = a
        .out
        .unwrap_or_else(|| PathBuf::from(format!("{id}-{}", info.name)));
    std::fs::create_dir_all(&dir)
        .map_err(|e| UsageError(format!("--out: {}: {e}", dir.display())))?;
    let mut files = Vec::new();
    for f in &info.files {
        if f.contains('/') || f.contains("..") {
            return Err(anyhow::anyhow!(
                "the server listed an unsafe file name {f:?}"
            ));
        }
        let r = check(
            a.conn.request(
                "GET",
                &format!("/v1/jobs/{id}/checkpoints/{}?file={f}", info.name),
                None,
            )?,
            "checkpoint",
        )?;
        aviary_server::storage::write_atomic(&dir.join(f), &r.body)?;
        files.push(serde_json::json!({"file": f, "bytes": r.body.len()}));
    }
    if let Some(f) = info.files.iter().find(|f| *f == "model.safetensors") {
        let (_, sum) = aviary_learners::checkpoint::sha256_file(&dir.join(f))
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        if !info.sha256.is_empty() && sum != info.sha256 {
            return Err(anyhow::anyhow!(
                "{f}: sha256 {sum} does not match the server's {}",
                info.sha256
            ));
        }
    }
    println!(
        "{}",
        serde_json::json!({"job": id, "checkpoint": info.name, "step": info.step, "dir": dir, "files": files})
    );
    Ok(())
}
