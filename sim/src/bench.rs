//! Simulator throughput measurement behind `aviary bench sim`.

use std::time::Instant;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use aviary_proto::world::OrchardConfig;
use aviary_proto::{EpisodeSpec, OrchardScenario, PolicySpec, WorldKind, WorldSpec};

use crate::episode::{Episode, ExpertPolicy, Policy};
use crate::error::SimError;
use crate::experts::ddp::DdpParams;
use crate::experts::orchard_teacher;
use crate::math::DVec3;
use crate::quadrotor::rapier_body::RapierQuadrotor;
use crate::quadrotor::{QuadrotorParams, QuadrotorState};
use crate::world::orchard::Orchard;

/// Options of the simulator benchmark.
#[derive(Debug, Clone)]
pub struct SimBenchOptions {
    /// Worlds stepped in parallel.
    pub worlds: usize,
    /// Least wall time per measurement, seconds.
    pub seconds: f64,
    /// Threads of the parallel measurement (the machine's cores when `None`).
    pub threads: Option<usize>,
}

impl Default for SimBenchOptions {
    fn default() -> Self {
        Self {
            worlds: 64,
            seconds: 2.0,
            threads: None,
        }
    }
}

/// Results, as printed by `aviary bench sim --json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SimBenchReport {
    /// Physics steps per second flying one orchard world on one thread.
    pub single_world_steps_per_s: f64,
    /// Aggregate physics steps per second flying `worlds` orchard worlds in parallel.
    pub parallel_64_steps_per_s: f64,
    /// Threads used for the parallel measurement.
    pub threads: usize,
    /// Worlds in the parallel measurement.
    pub worlds: usize,
    /// The same vehicle through rapier's full rigid-body pipeline, steps per second (one
    /// thread), for comparison.
    pub rapier_pipeline_steps_per_s: f64,
    /// Clearance queries per physics step (conservative advancement makes them rare).
    pub clearance_queries_per_step: f64,
    /// Median DDP teacher solve time over orchard start states, milliseconds.
    pub ddp_median_solve_ms: f64,
    /// Physics step, seconds.
    pub physics_dt_s: f64,
    /// Median time of one exact grid EMD ([`crate::metrics::transport::grid_emd`]) between a
    /// 20-cell path and a dense Gaussian-like prediction on a 32 x 32 grid (SuReAL's
    /// visitation reward, once per step), milliseconds.
    #[serde(default)]
    pub grid_emd_path_ms: f64,
    /// The same between a uniform histogram and the prediction (every cell moves mass: the
    /// hard case), milliseconds.
    #[serde(default)]
    pub grid_emd_dense_ms: f64,
}

/// Medians over five predictions (centres moving across the map, a small noise floor so
/// every cell has mass) of the path and the dense grid EMD, milliseconds.
fn grid_emd_timings() -> (f64, f64) {
    use crate::metrics::transport::grid_emd;
    let cells = 32;
    let mut seed = 11u64;
    let mut noise = || {
        seed = seed
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (seed >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut path = vec![0.0f32; cells * cells];
    for k in 0..20 {
        path[(16 + k / 4) * cells + 4 + k] = 1.0;
    }
    let uniform = vec![1.0f32; cells * cells];
    let (mut a, mut b) = (Vec::new(), Vec::new());
    for trial in 0..5 {
        let (cr, cc) = (8.0 + 4.0 * trial as f64, 20.0 - 2.0 * trial as f64);
        let pred: Vec<f32> = (0..cells * cells)
            .map(|k| {
                let (r, c) = ((k / cells) as f64, (k % cells) as f64);
                ((-((r - cr).powi(2) + (c - cc).powi(2)) / 40.0).exp() + 1e-3 * noise()) as f32
            })
            .collect();
        let t0 = Instant::now();
        let _ = grid_emd(&path, &pred, cells, 0.147);
        a.push(t0.elapsed().as_secs_f64() * 1e3);
        let t0 = Instant::now();
        let _ = grid_emd(&uniform, &pred, cells, 0.147);
        b.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    (median(a), median(b))
}

/// One prepared world: the episode at its start and the expert's first command computed, so
/// the timed part is stepping only (and the expert's cheap per-action work).
struct Prepared {
    episode: Episode,
    policy: ExpertPolicy,
}

fn prepare(n: usize) -> Result<Vec<Prepared>, SimError> {
    // Episodes fly their full time limit: an unreachable success tolerance keeps them going
    // after they reach the fruit (they hover there, still integrating).
    let config = OrchardConfig {
        success_position_m: 1e-9,
        ..OrchardConfig::default()
    };
    (0..n)
        .map(|i| {
            let scenario = if i % 2 == 0 {
                OrchardScenario::HeadOn
            } else {
                OrchardScenario::Hidden
            };
            let world = WorldSpec {
                orchard: Some(config.clone()),
                ..WorldSpec::orchard(scenario)
            };
            let spec = EpisodeSpec::new(world, i as u64, PolicySpec::Expert);
            let episode = Episode::new(&spec)?;
            let mut policy = ExpertPolicy::new();
            let _ = policy.act(&episode);
            Ok(Prepared { episode, policy })
        })
        .collect()
}

/// Flies clones of `worlds` to their end; returns (physics steps, clearance queries).
fn fly(worlds: &[Prepared]) -> (u64, u64) {
    let mut steps = 0;
    let mut queries = 0;
    for w in worlds {
        let mut ep = w.episode.clone();
        let mut policy = w.policy.clone();
        while ep.outcome().is_none() {
            let cmd = policy.act(&ep);
            if ep.step(&cmd).is_err() {
                break;
            }
        }
        steps += ep.physics_steps();
        queries += ep.clearance_queries();
    }
    (steps, queries)
}

/// Runs the benchmark.
pub fn bench_sim(opts: &SimBenchOptions) -> Result<SimBenchReport, SimError> {
    let threads = opts
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let worlds = prepare(opts.worlds.max(1))?;
    let dt = worlds[0].episode.spec().physics_dt_s;

    // One world, one thread.
    let single = &worlds[..1];
    let _ = fly(single);
    let t0 = Instant::now();
    let (mut steps, mut queries) = (0u64, 0u64);
    while t0.elapsed().as_secs_f64() < opts.seconds {
        let (s, q) = fly(single);
        steps += s;
        queries += q;
    }
    let single_rate = steps as f64 / t0.elapsed().as_secs_f64();
    let queries_per_step = queries as f64 / steps.max(1) as f64;

    // Many worlds: each thread takes a block of worlds and flies them to the end, so threads
    // synchronise once per round instead of once per step.
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| SimError::Invalid(aviary_proto::FieldError::new("threads", e.to_string())))?;
    let chunk = worlds.len().div_ceil(threads);
    let t0 = Instant::now();
    let mut steps = 0u64;
    while t0.elapsed().as_secs_f64() < opts.seconds {
        steps += pool.install(|| worlds.par_chunks(chunk).map(|c| fly(c).0).sum::<u64>());
    }
    let parallel_rate = steps as f64 / t0.elapsed().as_secs_f64();

    // rapier's pipeline with the same vehicle, hovering.
    let p = QuadrotorParams::default();
    let w = p.hover_rotor_speed();
    let mut state = QuadrotorState::at_rest(DVec3::new(0.0, 0.0, 2.0), 0.0);
    state.rotor_speeds = [w; 4];
    let mut rq = RapierQuadrotor::new(p, state, dt);
    let n = 20_000;
    let t0 = Instant::now();
    for _ in 0..n {
        rq.step(&[w; 4]);
    }
    let rapier_rate = n as f64 / t0.elapsed().as_secs_f64();

    // DDP solve times from the orchard start states.
    let mut solves = Vec::new();
    for prepared in worlds.iter().take(64) {
        if let crate::episode::Task::Orchard(o) = prepared.episode.task() {
            solves.push(teacher_solve_time(
                &o.orchard,
                prepared.episode.quadrotor().params().collision_radius_m,
            ));
        }
    }
    solves.sort_by(f64::total_cmp);
    let median = solves.get(solves.len() / 2).copied().unwrap_or(0.0) * 1000.0;
    let (grid_emd_path_ms, grid_emd_dense_ms) = grid_emd_timings();

    Ok(SimBenchReport {
        single_world_steps_per_s: single_rate,
        parallel_64_steps_per_s: parallel_rate,
        threads,
        worlds: worlds.len(),
        rapier_pipeline_steps_per_s: rapier_rate,
        clearance_queries_per_step: queries_per_step,
        ddp_median_solve_ms: median,
        physics_dt_s: dt,
        grid_emd_path_ms,
        grid_emd_dense_ms,
    })
}

fn teacher_solve_time(orchard: &Orchard, radius: f64) -> f64 {
    orchard_teacher::plan(
        orchard,
        &DdpParams::default(),
        0.0,
        orchard.start_position,
        DVec3::ZERO,
        orchard.start_yaw,
        radius,
    )
    .map_or(0.0, |p| p.solve_time_s)
}

/// The world kinds `aviary` accepts, for messages.
pub fn world_names() -> [&'static str; 3] {
    [
        WorldKind::ArenaCage.as_str(),
        WorldKind::ArenaLarge.as_str(),
        WorldKind::Orchard.as_str(),
    ]
}
