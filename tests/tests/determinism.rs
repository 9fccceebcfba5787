//! Same seed and config give the same episode bit for bit: across runs, across wall-clock
//! pacing and across parallel scheduling.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use rayon::prelude::*;

use aviary_proto::{EpisodeSpec, OrchardScenario, PolicySpec, WorldKind, WorldSpec};
use aviary_sim::episode::runner::{VecEpisodes, run_episode, run_many, run_with_policy};
use aviary_sim::episode::{ExpertPolicy, Policy, make_policy};
use aviary_tests::expert_spec;

fn json(spec: &EpisodeSpec) -> String {
    serde_json::to_string(&run_episode(spec).expect("episode")).expect("json")
}

#[test]
fn two_runs_of_a_seed_give_byte_identical_json() {
    for spec in [
        expert_spec(WorldKind::ArenaCage, 21),
        expert_spec(WorldKind::ArenaLarge, 22),
        EpisodeSpec::new(
            WorldSpec::orchard(OrchardScenario::Hidden),
            23,
            PolicySpec::Expert,
        ),
        EpisodeSpec::new(
            WorldSpec::orchard(OrchardScenario::NoFruit),
            24,
            PolicySpec::Expert,
        ),
    ] {
        assert_eq!(json(&spec), json(&spec), "{:?}", spec.world.kind);
    }
    // And different seeds differ.
    assert_ne!(
        json(&expert_spec(WorldKind::ArenaCage, 1)),
        json(&expert_spec(WorldKind::ArenaCage, 2))
    );
}

#[test]
fn wall_clock_pace_does_not_change_the_physics() {
    let spec = expert_spec(WorldKind::ArenaCage, 5);
    let fast = json(&spec);
    // Paced at 20x real time (an episode of a few seconds of sim time takes a few hundred ms).
    let mut expert = ExpertPolicy::new();
    let paced =
        run_with_policy(&spec, &mut expert as &mut dyn Policy, Some(20.0)).expect("episode");
    assert_eq!(fast, serde_json::to_string(&paced).expect("json"));
}

#[test]
fn parallel_runs_equal_sequential_runs() {
    let specs: Vec<EpisodeSpec> = (0..16)
        .map(|i| {
            if i % 2 == 0 {
                expert_spec(WorldKind::ArenaCage, i)
            } else {
                EpisodeSpec::new(
                    WorldSpec::orchard(OrchardScenario::HeadOn),
                    i,
                    PolicySpec::Expert,
                )
            }
        })
        .collect();
    let sequential: Vec<String> = specs.iter().map(json).collect();
    let parallel: Vec<String> = run_many(&specs)
        .into_iter()
        .map(|r| serde_json::to_string(&r.expect("episode")).expect("json"))
        .collect();
    assert_eq!(sequential, parallel);
    // A one-thread pool gives the same bytes as the default pool.
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool");
    let one: Vec<String> = pool.install(|| specs.par_iter().map(json).collect());
    assert_eq!(sequential, one);

    // Lock-step stepping gives the same episodes as running them one by one.
    let mut vec = VecEpisodes::new(&specs).expect("episodes");
    let mut policies: Vec<Box<dyn Policy>> = specs.iter().map(|s| make_policy(&s.policy)).collect();
    vec.run(&mut policies).expect("run");
    let lockstep: Vec<String> = vec
        .episodes()
        .iter()
        .map(|e| serde_json::to_string(&e.record()).expect("json"))
        .collect();
    assert_eq!(sequential, lockstep);
}
