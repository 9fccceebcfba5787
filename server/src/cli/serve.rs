//! `aviary serve [--addr 127.0.0.1:8080] [--data-dir ./aviary-data]`: the training server.

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::Context;
use aviary_server::serve::{ServeOptions, serve};
use clap::Args;

/// `aviary serve` options.
#[derive(Debug, Args, Default)]
pub struct ServeArgs {
    /// Address to listen on (port 0: any free port).
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub addr: Option<SocketAddr>,
    /// Data directory: database, token, job files.
    #[arg(long, default_value = "./aviary-data")]
    pub data_dir: Option<PathBuf>,
    /// API token (default: AVIARY_TOKEN, else the one stored in the data directory,
    /// generated on first start).
    #[arg(long)]
    pub token: Option<String>,
    /// Jobs running at once; 0 accepts and queues jobs without running any (to drain a
    /// machine, or to check a client against the API without spending its cores).
    #[arg(long, default_value_t = 1)]
    pub max_running: usize,
    /// Jobs that may wait in the queue.
    #[arg(long, default_value_t = 100)]
    pub max_queued: usize,
    /// Largest request body, bytes.
    #[arg(long, default_value_t = 1 << 20)]
    pub body_limit: usize,
}

/// Runs `aviary serve`.
pub fn run(a: ServeArgs) -> anyhow::Result<()> {
    let opts = ServeOptions {
        addr: a
            .addr
            .unwrap_or_else(|| SocketAddr::from(([127, 0, 0, 1], 8080))),
        data_dir: a.data_dir.unwrap_or_else(|| PathBuf::from("./aviary-data")),
        token: a
            .token
            .or_else(|| std::env::var("AVIARY_TOKEN").ok())
            .filter(|t| !t.is_empty()),
        max_running: a.max_running,
        max_queued: a.max_queued.max(1),
        body_limit: a.body_limit.max(1024),
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    rt.block_on(serve(opts)).map_err(|e| match e {
        aviary_server::serve::ServeError::Io { .. } => super::UsageError(e.to_string()).into(),
        other => anyhow::Error::from(other),
    })
}
