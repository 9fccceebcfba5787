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
    /// Training samples per second (forward + backward + Adam) of ResNet8 and the U-Net.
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
        } => {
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
            }
            Ok(())
        }
        BenchWhat::Train {
            json,
            seconds,
            device,
        } => {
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
            }
            Ok(())
        }
        BenchWhat::Render { json, seconds } => {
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
    }
}
