//! `aviary bench`.

use clap::{Args, Subcommand};

use aviary_sim::bench::{SimBenchOptions, bench_sim};
use aviary_sim::render::bench::bench_render;

use super::sim_error;

/// Arguments of `aviary bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    #[command(subcommand)]
    what: BenchWhat,
}

#[derive(Debug, Subcommand)]
enum BenchWhat {
    /// Physics steps per second: one orchard world, and 64 in parallel.
    Sim {
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
        /// Least seconds per measurement.
        #[arg(long, default_value_t = 3.0)]
        seconds: f64,
        /// Threads for the parallel measurement (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
    },
    /// Training samples per second (forward + backward + Adam) of ResNet8, the U-Net, the
    /// LingUNet and PVN2's whole Stage 1 step.
    Train {
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
        /// Least seconds per measurement.
        #[arg(long, default_value_t = 3.0)]
        seconds: f64,
        /// Device: flex (CPU), vulkan, cuda or auto (default: AVIARY_DEVICE or flex).
        #[arg(long)]
        device: Option<String>,
    },
    /// The HTTP API under load while a training job runs: p50/p99 latency of `GET /v1/jobs`
    /// at a fixed request rate, and SSE subscribers on the job's events (none may miss one).
    Server {
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
        /// Requests per second.
        #[arg(long, default_value_t = 1000.0)]
        rate: f64,
        /// Seconds of the request phase.
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Keep-alive connections carrying the requests.
        #[arg(long, default_value_t = 32)]
        connections: usize,
        /// SSE subscribers on the training job's event stream.
        #[arg(long, default_value_t = 500)]
        subscribers: usize,
        /// Seconds the subscribers follow the job before it is cancelled.
        #[arg(long, default_value_t = 10.0)]
        sse_seconds: f64,
    },
    /// Live flights: time to the first event and per-decision latency (p50, p99) at real
    /// time and full speed, and how much two real-time flights slow a training job (trains
    /// the toy PVN2 preset three times: a few minutes).
    Flights {
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
        /// Flights per pace.
        #[arg(long, default_value_t = 5)]
        flights: usize,
        /// Decisions per real-time flight (half a second each).
        #[arg(long, default_value_t = 20)]
        real_time_actions: u32,
        /// Training runs alone and beside two flights, alternately.
        #[arg(long, default_value_t = 2)]
        training_rounds: usize,
    },
    /// Vector-environment steps per second with rendering (the loop the Python package's
    /// Gymnasium environments run), for each world and number of sub-environments.
    Envs {
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
        /// Least seconds per measurement.
        #[arg(long, default_value_t = 3.0)]
        seconds: f64,
        /// Sub-environment counts, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "1,8,64")]
        num_envs: Vec<usize>,
        /// Worlds, comma-separated (`arena-cage`, `arena-large`, `orchard`).
        #[arg(long, value_delimiter = ',', default_value = "arena-cage,orchard")]
        worlds: Vec<String>,
    },
    /// Frames per second of 128x96 RGB + mask + depth, one view and 64 views per submission.
    Render {
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
        /// Least seconds per measurement.
        #[arg(long, default_value_t = 3.0)]
        seconds: f64,
    },
}

/// Runs `aviary bench`.
pub fn run(a: BenchArgs) -> anyhow::Result<()> {
    match a.what {
        BenchWhat::Sim {
            json,
            seconds,
            threads,
        } => sim(json, seconds, threads),
        BenchWhat::Train {
            json,
            seconds,
            device,
        } => train(json, seconds, device),
        BenchWhat::Server {
            json,
            rate,
            seconds,
            connections,
            subscribers,
            sse_seconds,
        } => server(json, rate, seconds, connections, subscribers, sse_seconds),
        BenchWhat::Envs {
            json,
            seconds,
            num_envs,
            worlds,
        } => envs(json, seconds, &num_envs, &worlds),
        BenchWhat::Render { json, seconds } => render(json, seconds),
        BenchWhat::Flights {
            json,
            flights: n,
            real_time_actions,
            training_rounds,
        } => flights(json, n, real_time_actions, training_rounds),
    }
}

/// `aviary bench sim`.
fn sim(json: bool, seconds: f64, threads: Option<usize>) -> anyhow::Result<()> {
    if threads == Some(0) {
        return Err(super::UsageError("--threads: must be at least 1".into()).into());
    }
    let r = bench_sim(&SimBenchOptions {
        worlds: 64,
        seconds,
        threads,
    })
    .map_err(sim_error)?;
    if json {
        println!("{}", serde_json::to_string(&r)?);
    } else {
        println!("physics step            {:.1} ms", r.physics_dt_s * 1e3);
        println!(
            "1 orchard world         {:>12.0} steps/s (1 thread)",
            r.single_world_steps_per_s
        );
        println!(
            "{} orchard worlds       {:>12.0} steps/s ({} threads)",
            r.worlds, r.parallel_64_steps_per_s, r.threads
        );
        println!(
            "rapier full pipeline    {:>12.0} steps/s (1 thread, for comparison)",
            r.rapier_pipeline_steps_per_s
        );
        println!(
            "clearance queries/step  {:>12.4}",
            r.clearance_queries_per_step
        );
        println!("DDP median solve        {:>12.2} ms", r.ddp_median_solve_ms);
        println!(
            "grid EMD 32x32          {:>12.2} ms path, {:.2} ms dense",
            r.grid_emd_path_ms, r.grid_emd_dense_ms
        );
    }
    Ok(())
}

/// `aviary bench train`.
fn train(json: bool, seconds: f64, device: Option<String>) -> anyhow::Result<()> {
    let (dev, label) = aviary_learners::device::select(device.as_deref())
        .map_err(|e| super::UsageError(format!("--device: {e}")))?;
    let r = aviary_learners::bench::bench_train(&dev, label, seconds)?;
    if json {
        println!("{}", serde_json::to_string(&r)?);
    } else {
        println!(
            "backend                          {} ({} threads)",
            r.backend, r.threads
        );
        println!(
            "ResNet8 64x64 batch 32           {:>8.1} samples/s",
            r.resnet8_64x64_batch32_samples_per_s
        );
        println!(
            "ResNet8 128x96 batch 32          {:>8.1} samples/s",
            r.resnet8_128x96_batch32_samples_per_s
        );
        println!(
            "U-Net 64x64 batch 16             {:>8.1} samples/s",
            r.unet_64x64_batch16_samples_per_s
        );
        println!(
            "latency batch 1 (ms)             ResNet8 64x64 {:.2}, 128x96 {:.2}, U-Net {:.2}",
            r.resnet8_64x64_latency_batch1_ms,
            r.resnet8_128x96_latency_batch1_ms,
            r.unet_64x64_latency_batch1_ms
        );
        println!(
            "LingUNet 64x64 batch 10          {:>8.1} maps/s",
            r.lingunet_64x64_batch10_maps_per_s
        );
        println!(
            "PVN2 Stage 1 (10-frame flight)   {:>8.1} frames/s",
            r.pvn2_stage1_frames_per_s
        );
        println!(
            "latency batch 1 (ms)             LingUNet {:.2}, Stage 1 one frame {:.2}",
            r.lingunet_64x64_latency_batch1_ms, r.pvn2_stage1_latency_batch1_ms
        );
    }
    Ok(())
}

/// `aviary bench server`.
fn server(
    json: bool,
    rate: f64,
    seconds: f64,
    connections: usize,
    subscribers: usize,
    sse_seconds: f64,
) -> anyhow::Result<()> {
    if !(rate > 0.0 && rate <= 100_000.0) {
        return Err(super::UsageError("--rate: must be in (0, 100000]".into()).into());
    }
    if !(seconds > 0.0 && sse_seconds >= 0.0) {
        return Err(super::UsageError("--seconds/--sse-seconds: must be positive".into()).into());
    }
    if connections == 0 || connections > 1000 {
        return Err(super::UsageError("--connections: must be 1..=1000".into()).into());
    }
    if subscribers > 5000 {
        return Err(super::UsageError("--subscribers: at most 5000".into()).into());
    }
    let r = aviary_server::bench::bench_server(&aviary_server::bench::ServerBenchOptions {
        rate,
        seconds,
        connections,
        subscribers,
        sse_seconds,
    })?;
    if json {
        println!("{}", serde_json::to_string(&r)?);
    } else {
        println!(
            "GET /v1/jobs at {:.0}/s (achieved {:.0}/s, job {}): p50 {:.2} ms, p90 {:.2} ms, p99 {:.2} ms, max {:.2} ms, {} failed",
            r.target_rate,
            r.achieved_rate,
            r.job_state_during_load,
            r.list_jobs_p50_ms,
            r.list_jobs_p90_ms,
            r.list_jobs_p99_ms,
            r.list_jobs_max_ms,
            r.requests_failed
        );
        println!(
            "SSE: {} subscribers, {} events each expected, {} dropped, {} streams completed",
            r.sse_subscribers, r.sse_events_expected, r.sse_events_dropped, r.sse_streams_completed
        );
        println!(
            "training during load: {:.1} samples/s",
            r.train_samples_per_s
        );
    }
    Ok(())
}

/// `aviary bench envs`.
fn envs(json: bool, seconds: f64, num_envs: &[usize], worlds: &[String]) -> anyhow::Result<()> {
    if let Some(n) = num_envs.iter().find(|&&n| n == 0 || n > 4096) {
        return Err(super::UsageError(format!("--num-envs: {n} is not in 1..=4096")).into());
    }
    if !(seconds.is_finite() && seconds > 0.0) {
        return Err(super::UsageError("--seconds: must be positive".into()).into());
    }
    let kinds = worlds
        .iter()
        .map(|w| {
            aviary_proto::WorldKind::parse(w).ok_or_else(|| {
                super::UsageError(format!(
                    "--worlds: {w:?} is not arena-cage, arena-large or orchard"
                ))
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    let r = aviary_sim::vector_env::bench::bench_envs(&kinds, num_envs, seconds)?;
    if json {
        println!("{}", serde_json::to_string(&r)?);
    } else {
        println!("image {} RGB, {} threads", r.image, r.threads);
        for row in &r.rows {
            println!(
                "{:<12} num_envs {:>4}  {:>9.1} env steps/s  ({:.1} vector steps/s, {} episodes ended)",
                row.world,
                row.num_envs,
                row.env_steps_per_s,
                row.vector_steps_per_s,
                row.episodes_ended
            );
        }
    }
    Ok(())
}

/// `aviary bench render`.
fn render(json: bool, seconds: f64) -> anyhow::Result<()> {
    let r = bench_render(seconds)?;
    if json {
        println!("{}", serde_json::to_string(&r)?);
    } else {
        println!("adapter                 {} ({})", r.adapter, r.backend);
        println!(
            "batch 1                 {:>8.0} frames/s",
            r.frames_per_s_batch1
        );
        println!(
            "batch 64                {:>8.0} frames/s",
            r.frames_per_s_batch64
        );
        println!(
            "arena-cage batch 64     {:>8.0} frames/s",
            r.arena_cage_frames_per_s_batch64
        );
        println!("instances per view      {:>8.1}", r.instances_per_view);
    }
    Ok(())
}

/// `aviary bench flights`.
fn flights(
    json: bool,
    n: usize,
    real_time_actions: u32,
    training_rounds: usize,
) -> anyhow::Result<()> {
    if !(1..=10).contains(&training_rounds) {
        return Err(super::UsageError("--training-rounds: must be 1..=10".into()).into());
    }
    if n == 0 || n > 100 {
        return Err(super::UsageError("--flights: must be 1..=100".into()).into());
    }
    if !(1..=1000).contains(&real_time_actions) {
        return Err(super::UsageError("--real-time-actions: must be 1..=1000".into()).into());
    }
    let r = aviary_server::bench::flights::bench_flights(
        &aviary_server::bench::flights::FlightBenchOptions {
            flights: n,
            real_time_actions,
            training_rounds,
        },
    )?;
    if json {
        println!("{}", serde_json::to_string(&r)?);
        return Ok(());
    }
    for (name, p) in [("real time", &r.real_time), ("max speed", &r.max_speed)] {
        println!(
            "{name}: {} flights, {} decisions; first event p50 {:.0} ms, p99 {:.0} ms; per decision p50 {:.1} ms, p99 {:.1} ms",
            p.flights,
            p.decisions,
            p.first_event_p50_ms,
            p.first_event_p99_ms,
            p.decision_p50_ms,
            p.decision_p99_ms
        );
    }
    println!(
        "training: {:.1} s alone ({:?}), {:.1} s with two flights ({:?}; {} flown): {:+.1}%",
        r.training_alone_s,
        r.training_alone_runs_s,
        r.training_with_flights_s,
        r.training_with_flights_runs_s,
        r.flights_during_training,
        100.0 * r.training_slowdown
    );
    Ok(())
}
