//! The task-specific half of an episode.

use aviary_proto::{EpisodeSpec, OrchardScenario};

use crate::error::SimError;
use crate::instructions::{Instruction, generate_instruction};
use crate::math::{DVec2, DVec3};
use crate::path;
use crate::rng::{SimRng, stream, streams};
use crate::world::World;
use crate::world::arena::Arena;
use crate::world::orchard::Orchard;

/// Instruction following in a landmark arena.
#[derive(Debug, Clone)]
pub struct ArenaTask {
    /// The arena.
    pub arena: Arena,
    /// The instruction and its ground-truth path.
    pub instruction: Instruction,
    /// Cumulative arc length of the ground-truth path.
    pub cum: Vec<f64>,
}

/// Fruit approach in an orchard.
#[derive(Debug, Clone)]
pub struct OrchardTask {
    /// The orchard, fruit and start.
    pub orchard: Orchard,
}

/// What the drone is asked to do, and where.
#[derive(Debug, Clone)]
pub enum Task {
    /// Instruction following.
    Arena(ArenaTask),
    /// Fruit approach.
    Orchard(OrchardTask),
}

impl Task {
    /// Builds the task for `spec` from its seed.
    pub fn from_spec(spec: &EpisodeSpec) -> Result<Self, SimError> {
        let mut layout_rng: SimRng = stream(spec.seed, streams::LAYOUT);
        let mut task_rng: SimRng = stream(spec.seed, streams::TASK);
        if let Some(config) = spec.world.arena_config() {
            use rand::RngExt;
            // A layout that leaves no room for an instruction is redrawn (rare).
            for _ in 0..20 {
                let arena = Arena::generate(spec.world.kind, &config, &mut layout_rng, spec.seed)?;
                let k = task_rng.random_range(config.segments_min..=config.segments_max);
                if let Some(instruction) = generate_instruction(&arena, k, &mut task_rng) {
                    return Ok(Self::arena(arena, instruction));
                }
            }
            return Err(SimError::Generation {
                what: "instruction",
                attempts: 20,
                seed: spec.seed,
            });
        }
        let config = spec.world.orchard_config().unwrap_or_default();
        let orchard = Orchard::generate(
            &config,
            spec.world.scenario,
            &mut layout_rng,
            &mut task_rng,
            spec.seed,
        )?;
        Ok(Task::Orchard(OrchardTask { orchard }))
    }

    /// An arena task for a given instruction (e.g. loaded from a dataset).
    pub fn arena(arena: Arena, instruction: Instruction) -> Self {
        let cum = path::cumulative(&instruction.path);
        Task::Arena(ArenaTask {
            arena,
            instruction,
            cum,
        })
    }

    /// The world geometry.
    pub fn world(&self) -> &World {
        match self {
            Task::Arena(a) => &a.arena.world,
            Task::Orchard(o) => &o.orchard.world,
        }
    }

    /// Where and facing which way the drone starts.
    pub fn start(&self) -> (DVec3, f64) {
        match self {
            Task::Arena(a) => {
                let s: DVec2 = a.instruction.start();
                (
                    DVec3::new(s.x, s.y, a.arena.config.flight_height_m),
                    a.instruction.start_yaw,
                )
            }
            Task::Orchard(o) => (o.orchard.start_position, o.orchard.start_yaw),
        }
    }

    /// Sim time between actions, seconds.
    pub fn action_period(&self) -> f64 {
        match self {
            Task::Arena(a) => a.arena.config.action_period_s,
            Task::Orchard(o) => o.orchard.config.action_period_s,
        }
    }

    /// The orchard scenario, if an orchard task.
    pub fn scenario(&self) -> Option<OrchardScenario> {
        match self {
            Task::Arena(_) => None,
            Task::Orchard(o) => Some(o.orchard.scenario),
        }
    }
}
