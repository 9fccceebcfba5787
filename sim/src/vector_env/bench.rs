//! Vector-environment throughput behind `aviary bench envs`: the same loop the Python
//! package's `bench/bench_envs.py` runs through Gymnasium, so the two measure the binding's
//! overhead.

use std::time::Instant;

use serde::{Deserialize, Serialize};

use aviary_proto::WorldKind;

use super::{VectorEnv, VectorEnvConfig, VectorEnvError};

/// One measurement.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EnvBenchRow {
    /// World family.
    pub world: String,
    /// Sub-environments.
    pub num_envs: usize,
    /// Vector steps per second (each steps every sub-environment once).
    pub vector_steps_per_s: f64,
    /// Sub-environment steps per second (`num_envs x vector_steps_per_s`): rendered frames
    /// and action periods per second.
    pub env_steps_per_s: f64,
    /// Episodes that ended during the measurement.
    pub episodes_ended: usize,
}

/// Results, as printed by `aviary bench envs --json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EnvBenchReport {
    /// Image size, pixels (`width x height`).
    pub image: String,
    /// Threads of the physics pool.
    pub threads: usize,
    /// One row per world and `num_envs`.
    pub rows: Vec<EnvBenchRow>,
}

/// The benchmark's fixed policy: forward at 0.3 m/s in arenas (never stopping), a slow
/// forward creep in the orchard, so episodes fly, end and autoreset as in training.
pub fn bench_actions(kind: WorldKind, num_envs: usize) -> Vec<f32> {
    let row: &[f32] = if kind.is_arena() {
        &[0.3, 0.05, 0.0]
    } else {
        &[0.02, 0.0, 0.0, 0.02]
    };
    row.iter()
        .copied()
        .cycle()
        .take(row.len() * num_envs)
        .collect()
}

/// Steps `num_envs` sub-environments of each world (default camera, RGB only) for at least
/// `seconds` per measurement, after one warm-up step.
pub fn bench_envs(
    worlds: &[WorldKind],
    num_envs: &[usize],
    seconds: f64,
) -> Result<EnvBenchReport, VectorEnvError> {
    let config = VectorEnvConfig::default();
    let i = config.vision.intrinsics;
    let mut rows = Vec::new();
    for &kind in worlds {
        for &n in num_envs {
            let mut env = VectorEnv::new(kind, config.clone(), n, 0)?;
            let actions = bench_actions(kind, n);
            env.reset(&[])?;
            env.step(&actions)?;
            let t0 = Instant::now();
            let (mut steps, mut ended) = (0usize, 0usize);
            while t0.elapsed().as_secs_f64() < seconds {
                let t = env.step(&actions)?;
                ended += t.ended.iter().flatten().count();
                steps += 1;
            }
            let per_s = steps as f64 / t0.elapsed().as_secs_f64();
            rows.push(EnvBenchRow {
                world: kind.as_str().to_string(),
                num_envs: n,
                vector_steps_per_s: per_s,
                env_steps_per_s: per_s * n as f64,
                episodes_ended: ended,
            });
        }
    }
    Ok(EnvBenchReport {
        image: format!("{}x{}", i.width, i.height),
        threads: rayon::current_num_threads(),
        rows,
    })
}
