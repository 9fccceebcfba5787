//! `aviary serve [--addr 127.0.0.1:8080] [--data-dir ./aviary-data]`: the training server.

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::Context;
use aviary_server::serve::{ServeOptions, serve};
use clap::Args;

/// `aviary serve` options.
#[derive(Debug, Args)]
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
    /// Live flights (`POST /v1/flights`) flying at once; further requests answer 429.
    #[arg(long, default_value_t = 2)]
    pub max_flights: usize,
    /// Largest request body, bytes.
    #[arg(long, default_value_t = 1 << 20)]
    pub body_limit: usize,
    /// A Ray cluster's dashboard (`http://HOST:8265`): jobs with `"executor": "ray"` are
    /// submitted there through the Ray Jobs API.
    #[arg(long)]
    pub ray_address: Option<String>,
    /// Bearer token of the Ray Jobs API (default: RAY_AUTH_TOKEN, where set).
    #[arg(long, requires = "ray_address")]
    pub ray_token: Option<String>,
    /// The URL Ray drivers reach this server at (default: the address it listens on).
    #[arg(long, requires = "ray_address")]
    pub ray_callback_url: Option<String>,
    /// The Python interpreter that runs the driver on the cluster (it must import the
    /// `aviary` package and `ray`; default `python`).
    #[arg(long, requires = "ray_address")]
    pub ray_python: Option<String>,
}

impl Default for ServeArgs {
    /// What `aviary serve` parses to with no options, so that a bare `aviary` serves the same
    /// way (a derived default would run no jobs and allow no flights).
    fn default() -> Self {
        use clap::Parser;
        #[derive(Parser)]
        struct Bare {
            #[command(flatten)]
            serve: ServeArgs,
        }
        Bare::parse_from(["aviary"]).serve
    }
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
        max_flights: a.max_flights.max(1),
        body_limit: a.body_limit.max(1024),
        ray: a
            .ray_address
            .map(|address| aviary_server::serve::RayOptions {
                address,
                token: a
                    .ray_token
                    .or_else(|| std::env::var("RAY_AUTH_TOKEN").ok())
                    .filter(|t| !t.is_empty()),
                callback_url: a.ray_callback_url,
                python: a.ray_python.unwrap_or_else(|| "python".into()),
            }),
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    rt.block_on(serve(opts)).map_err(|e| match e {
        aviary_server::serve::ServeError::Io { .. } | aviary_server::serve::ServeError::Ray(_) => {
            super::UsageError(e.to_string()).into()
        }
        other => anyhow::Error::from(other),
    })
}
