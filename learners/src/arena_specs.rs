//! Episode specs of arena flights flown by the expert (the carrot planner): the seeds, the
//! world preset, its landmark pool and the drone's start heading. PVN2's oracle data and
//! evaluation sets and few-shot grounding's flights all draw their episodes from here.

use aviary_proto::world::{ArenaConfig, LandmarkSet, StartHeading, WorldKind};
use aviary_proto::{EpisodeSpec, PolicySpec, WorldSpec};

/// Arena episode specs for oracle flights: `n` seeds from `first_seed` in world `kind`'s
/// preset.
pub fn oracle_specs(kind: WorldKind, first_seed: u64, n: usize) -> Vec<EpisodeSpec> {
    oracle_specs_in(
        kind,
        LandmarkSet::Catalogue,
        StartHeading::default(),
        first_seed,
        n,
    )
}

/// [`oracle_specs`] whose arenas draw their landmarks from `set` and whose drone starts
/// facing as `heading` says.
pub fn oracle_specs_in(
    kind: WorldKind,
    set: LandmarkSet,
    heading: StartHeading,
    first_seed: u64,
    n: usize,
) -> Vec<EpisodeSpec> {
    let mut world = WorldSpec::preset(kind);
    let mut arena = if kind == WorldKind::ArenaLarge {
        ArenaConfig::large()
    } else {
        ArenaConfig::cage()
    };
    if set != arena.landmark_set || heading != arena.start_heading {
        arena.landmark_set = set;
        arena.start_heading = heading;
        world.arena = Some(arena);
    }
    (0..n as u64)
        .map(|i| {
            EpisodeSpec::new(
                world.clone(),
                first_seed.wrapping_add(i),
                PolicySpec::Expert,
            )
        })
        .collect()
}
