//! `aviary bench server` (the API under load while a training job runs, [`server_load`])
//! and `aviary bench flights` (live flights' latency and their cost to training,
//! [`flights`]): both drive an `aviary serve` child process of this same binary.

pub mod flights;
pub mod server_load;

pub use server_load::{ServerBenchOptions, ServerBenchReport, bench_server};

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};

/// Errors of the benchmark.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// Starting or talking to the server failed.
    #[error("{0}")]
    Server(String),
}

/// A benchmark error from anything printable.
pub(crate) fn err(e: impl std::fmt::Display) -> BenchError {
    BenchError::Server(e.to_string())
}

/// The token of the benchmark's server.
pub(crate) const TOKEN: &str = "bench-token";

/// An `aviary serve` child process with its own data directory (both go on drop).
pub(crate) struct ServerProcess {
    child: Child,
    pub(crate) addr: String,
    dir: PathBuf,
}

impl Drop for ServerProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// Starts `aviary serve` on 127.0.0.1 port 0 with `extra` options.
pub(crate) fn start_server(extra: &[&str]) -> Result<ServerProcess, BenchError> {
    let exe = std::env::current_exe().map_err(err)?;
    let dir = std::env::temp_dir().join(format!("aviary-bench-server-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut child = Command::new(exe)
        .args(["serve", "--addr", "127.0.0.1:0", "--data-dir"])
        .arg(&dir)
        .args(["--token", TOKEN])
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .map_err(err)?;
    let stdout = child
        .stdout
        .take()
        .ok_or_else(|| err("no stdout from aviary serve"))?;
    let mut first = String::new();
    BufReader::new(stdout).read_line(&mut first).map_err(err)?;
    let addr = first
        .trim()
        .strip_prefix("aviary: listening on http://")
        .map(|a| a.trim_end_matches('/').to_string())
        .ok_or_else(|| {
            err(format!(
                "unexpected first line from aviary serve: {first:?}"
            ))
        })?;
    Ok(ServerProcess { child, addr, dir })
}

/// One request with the benchmark's token.
pub(crate) fn blocking(
    addr: &str,
    method: &str,
    path: &str,
    body: Option<&[u8]>,
) -> Result<crate::client::Response, BenchError> {
    crate::client::request(addr, method, path, Some(TOKEN), &[], body)
        .map_err(|e| err(format!("{method} {path}: {e}")))
}

/// The `p`-th percentile of `sorted` (nearest rank), NaN when empty.
pub(crate) fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((p / 100.0) * (sorted.len() - 1) as f64).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}
