//! `aviary episode`.

use std::path::PathBuf;

use clap::{Args, ValueEnum};

use aviary_proto::{EpisodeSpec, OrchardScenario, PolicySpec, WorldKind, WorldSpec};
use aviary_sim::episode::runner::run_episode;

use super::{parse_scenario, parse_world, sim_error, write_atomic};

/// Who flies.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum PolicyArg {
    /// The task's privileged expert (carrot planner or DDP teacher).
    Expert,
    /// Hover in place.
    Hover,
}

/// Arguments of `aviary episode`.
#[derive(Debug, Args)]
pub struct EpisodeArgs {
    /// World: arena-cage, arena-large or orchard.
    #[arg(long, value_parser = parse_world)]
    world: WorldKind,
    /// Orchard scenario: head-on, hidden or no-fruit.
    #[arg(long, value_parser = parse_scenario)]
    scenario: Option<OrchardScenario>,
    /// Episode seed (layout, task, start).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Policy.
    #[arg(long, value_enum, default_value = "expert")]
    policy: PolicyArg,
    /// Physics step, seconds.
    #[arg(long, default_value_t = 0.002)]
    physics_dt: f64,
    /// Write the episode here: `*.mcap` as an MCAP episode log (camera and mask images,
    /// transforms, scene, actions, summary; opens in Foxglove), anything else as the JSON
    /// record (spec, summary, objects, trajectory, actions).
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Runs `aviary episode`.
pub fn run(a: EpisodeArgs) -> anyhow::Result<()> {
    if a.scenario.is_some() && a.world != WorldKind::Orchard {
        return Err(
            super::UsageError("--scenario: only the orchard world has scenarios".into()).into(),
        );
    }
    let world = WorldSpec {
        scenario: a.scenario.unwrap_or_default(),
        ..WorldSpec::preset(a.world)
    };
    let policy = match a.policy {
        PolicyArg::Expert => PolicySpec::Expert,
        PolicyArg::Hover => PolicySpec::Hover,
    };
    let mut spec = EpisodeSpec::new(world, a.seed, policy);
    spec.physics_dt_s = a.physics_dt;
    let record = run_episode(&spec).map_err(sim_error)?;
    if let Some(out) = &a.out {
        if out.extension().is_some_and(|e| e == "mcap") {
            use aviary_server::episode_log::{render_frames, write_mcap};
            let vision = aviary_sim::episode::vision::VisionConfig::default();
            let mut renderer = aviary_sim::render::Renderer::new()?;
            let frames = render_frames(&record, &vision, &mut renderer, 1, 0)?;
            write_mcap(&record, &frames, &vision, out)
                .map_err(|e| super::UsageError(format!("--out: {e}")))?;
        } else {
            write_atomic(out, &serde_json::to_string(&record)?)?;
        }
    }
    println!("{}", serde_json::to_string(&record.summary)?);
    Ok(())
}
