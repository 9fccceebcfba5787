//! `aviary serve`: opens the data directory, recovers interrupted jobs, starts the scheduler
//! and the HTTP server, and shuts down gracefully on SIGINT/SIGTERM (running jobs
//! checkpoint and stay `running`, to resume on the next start).

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use crate::api::{self, App};
use crate::jobs::{Hub, Scheduler};
use crate::storage::{ObjectStore, Store};

/// Options of `aviary serve`.
#[derive(Debug, Clone)]
pub struct ServeOptions {
    /// Address to bind (port 0 lets the OS choose).
    pub addr: SocketAddr,
    /// Data directory (database, token, job files).
    pub data_dir: PathBuf,
    /// Token override (`--token` / `AVIARY_TOKEN`).
    pub token: Option<String>,
    /// Jobs running at once.
    pub max_running: usize,
    /// Jobs that may wait in the queue.
    pub max_queued: usize,
    /// Live flights at once.
    pub max_flights: usize,
    /// Largest request body, bytes.
    pub body_limit: usize,
    /// The Ray cluster for `"executor": "ray"` jobs, if any.
    pub ray: Option<RayOptions>,
}

/// `aviary serve --ray-...`: where Ray jobs go.
#[derive(Debug, Clone)]
pub struct RayOptions {
    /// The Ray dashboard, `http://host:port` (the Jobs API).
    pub address: String,
    /// Its bearer token, where the cluster requires one.
    pub token: Option<String>,
    /// The URL drivers reach this server at (default: the address it listens on).
    pub callback_url: Option<String>,
    /// The Python interpreter of the driver's entrypoint on the cluster.
    pub python: String,
}

/// Errors starting the server.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// A file or socket problem.
    #[error("{what}: {source}")]
    Io {
        /// What was being done.
        what: String,
        /// The error.
        source: std::io::Error,
    },
    /// `--ray-address` is not an `http://host:port` URL.
    #[error(transparent)]
    Ray(#[from] crate::jobs::ray_cluster::RayError),
    /// The database failed.
    #[error(transparent)]
    Store(#[from] crate::storage::StoreError),
    /// The object database's files could not be opened.
    #[error(transparent)]
    Objects(#[from] crate::storage::ObjectError),
}

/// Runs the server until SIGINT/SIGTERM.
pub async fn serve(opts: ServeOptions) -> Result<(), ServeError> {
    let io = |what: String| move |source| ServeError::Io { what, source };
    std::fs::create_dir_all(opts.data_dir.join("jobs"))
        .map_err(io(format!("creating {}", opts.data_dir.display())))?;
    let store = Store::open(&opts.data_dir.join("aviary.sqlite3"))?;
    let objects = ObjectStore::open(&opts.data_dir.join("objects"), &store)?;
    let hub = Hub::new(store, objects, opts.data_dir.join("jobs"));
    let (token, created) = match &opts.token {
        Some(t) => (t.clone(), false),
        None => crate::token::load_or_create(&opts.data_dir)
            .map_err(io(format!("token in {}", opts.data_dir.display())))?,
    };
    let scheduler = Scheduler::new(hub.clone(), opts.max_running);
    scheduler.recover();
    let running = scheduler.running();
    let flights = crate::flights::Flights::new(&opts.data_dir, opts.max_flights);
    flights.warm_up();
    let app = Arc::new(App {
        hub: hub.clone(),
        flights,
        token: token.clone(),
        max_queued: opts.max_queued,
        running: running.clone(),
        requests: AtomicU64::new(0),
        latency_us: AtomicU64::new(0),
        latency_buckets: Default::default(),
        openapi: crate::api::document().to_string(),
    });
    let listener = tokio::net::TcpListener::bind(opts.addr)
        .await
        .map_err(io(format!("binding {}", opts.addr)))?;
    let local = listener
        .local_addr()
        .map_err(io("reading the bound address".into()))?;
    if let Some(r) = &opts.ray {
        let callback = r.callback_url.clone().unwrap_or_else(|| {
            let mut a = local;
            if a.ip().is_unspecified() {
                a.set_ip(std::net::Ipv4Addr::LOCALHOST.into());
            }
            format!("http://{a}")
        });
        let cluster = crate::jobs::ray_cluster::RayCluster {
            dashboard: crate::jobs::ray_cluster::dashboard_of(&r.address)?,
            token: r.token.clone(),
            callback_url: callback.trim_end_matches('/').to_string(),
            python: r.python.clone(),
            server_token: token.clone(),
        };
        tracing::info!(dashboard = %cluster.dashboard, callback = %cluster.callback_url, "Ray jobs enabled");
        let _ = hub.ray.set(cluster);
    }
    // One line on stdout that scripts (and tests) read: where the server listens.
    println!("aviary: listening on http://{local}/");
    if created {
        println!(
            "aviary: API token (stored in {}/token, shown once): {token}",
            opts.data_dir.display()
        );
        println!("aviary: web UI: http://{local}/#token={token}");
    } else {
        println!(
            "aviary: web UI: http://{local}/ (token in {}/token)",
            opts.data_dir.display()
        );
    }
    tracing::info!(%local, data_dir = %opts.data_dir.display(), "serving");
    tokio::spawn(scheduler.run());
    let router = api::router(app, opts.body_limit);
    let shutdown_hub = hub.clone();
    axum::serve(listener, router)
        .with_graceful_shutdown(async move {
            shutdown_signal().await;
            tracing::info!("shutting down: running jobs checkpoint");
            shutdown_hub.shutting_down.store(true, Ordering::Relaxed);
        })
        .await
        .map_err(io("serving".into()))?;
    // Give running jobs time to reach their checkpoint.
    for _ in 0..600 {
        if running.load(Ordering::Relaxed) == 0 {
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    Ok(())
}

async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    tokio::select! {
        _ = ctrl_c => {}
        _ = term => {}
    }
}
