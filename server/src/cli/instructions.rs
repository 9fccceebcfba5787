//! `aviary instructions`.

use std::path::PathBuf;

use clap::Args;

use aviary_proto::{EpisodeSpec, PolicySpec, WorldKind, WorldSpec};
use aviary_sim::episode::Task;
use aviary_sim::instructions::{InstructionRecord, InstructionSet};

use super::{UsageError, parse_world, sim_error, write_atomic};

/// Arguments of `aviary instructions`.
#[derive(Debug, Args)]
pub struct InstructionsArgs {
    /// Arena: arena-cage or arena-large.
    #[arg(long, value_parser = parse_world)]
    world: WorldKind,
    /// Number of instructions (one layout each).
    #[arg(long, default_value_t = 100)]
    n: u64,
    /// First seed; instruction i uses seed + i.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output file (JSON instruction set).
    #[arg(long)]
    out: PathBuf,
}

/// Runs `aviary instructions`.
pub fn run(a: InstructionsArgs) -> anyhow::Result<()> {
    if !a.world.is_arena() {
        return Err(UsageError(
            "--world: instructions need an arena world (arena-cage or arena-large)".into(),
        )
        .into());
    }
    let mut set = InstructionSet::default();
    for i in 0..a.n {
        let spec = EpisodeSpec::new(WorldSpec::preset(a.world), a.seed + i, PolicySpec::Expert);
        if let Task::Arena(t) = Task::from_spec(&spec).map_err(sim_error)? {
            set.instructions.push(InstructionRecord::from_instruction(
                a.world,
                &t.arena,
                &t.instruction,
            ));
        }
    }
    write_atomic(&a.out, &set.to_json())?;
    println!(
        "{}",
        serde_json::json!({"instructions": set.instructions.len(), "out": a.out})
    );
    Ok(())
}
