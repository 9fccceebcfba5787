//! Experts against their targets: the carrot planner on generated instruction segments and
//! the DDP teacher on orchard episodes.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use rayon::prelude::*;

use aviary_proto::world::ArenaConfig;
use aviary_proto::{EpisodeSpec, OrchardScenario, Outcome, PolicySpec, WorldKind, WorldSpec};
use aviary_sim::episode::runner::{run_many, run_with_policy};
use aviary_sim::episode::{ExpertPolicy, Policy};

#[test]
fn carrot_planner_completes_99_percent_of_500_cage_segments() {
    let mut config = ArenaConfig::cage();
    config.segments_min = 1;
    config.segments_max = 1;
    let world = WorldSpec {
        arena: Some(config),
        ..WorldSpec::preset(WorldKind::ArenaCage)
    };
    let specs: Vec<EpisodeSpec> = (0..500)
        .map(|seed| EpisodeSpec::new(world.clone(), seed, PolicySpec::Expert))
        .collect();
    let results = run_many(&specs);
    let mut failures = Vec::new();
    let mut ok = 0;
    for (seed, r) in results.iter().enumerate() {
        let r = r.as_ref().expect("episode builds");
        if r.summary.success {
            ok += 1;
        } else {
            failures.push((
                seed,
                r.summary.outcome,
                r.summary.collided_with.clone(),
                r.summary.instruction.clone(),
            ));
        }
    }
    println!("carrot planner: {ok}/500 segments; failures: {failures:?}");
    assert!(ok >= 495, "{ok}/500 successes; failures: {failures:?}");
}

#[test]
fn ddp_teacher_reaches_the_pre_grasp_pose_on_95_percent_of_200_orchard_episodes() {
    let runs: Vec<(u64, OrchardScenario)> = (0..200)
        .map(|seed| {
            (
                seed,
                if seed % 2 == 0 {
                    OrchardScenario::HeadOn
                } else {
                    OrchardScenario::Hidden
                },
            )
        })
        .collect();
    let results: Vec<(Outcome, Vec<f64>, String)> = runs
        .par_iter()
        .map(|(seed, scenario)| {
            let spec = EpisodeSpec::new(WorldSpec::orchard(*scenario), *seed, PolicySpec::Expert);
            let mut expert = ExpertPolicy::new();
            let r = run_with_policy(&spec, &mut expert as &mut dyn Policy, None)
                .expect("episode builds");
            (
                r.summary.outcome,
                expert.solve_times_s.clone(),
                scenario.as_str().to_string(),
            )
        })
        .collect();
    let ok = results.iter().filter(|r| r.0 == Outcome::Success).count();
    let crashes = results.iter().filter(|r| r.0 == Outcome::Crash).count();
    let mut solves: Vec<f64> = results.iter().flat_map(|r| r.1.iter().copied()).collect();
    solves.sort_by(f64::total_cmp);
    let median_ms = 1000.0 * solves[solves.len() / 2];
    let failures: Vec<_> = results
        .iter()
        .enumerate()
        .filter(|(_, r)| r.0 != Outcome::Success)
        .map(|(i, r)| (i, r.0, r.2.clone()))
        .collect();
    println!(
        "ddp teacher: {ok}/200 reached, {crashes} crashes, {} solves, median solve {median_ms:.2} ms; failures {failures:?}",
        solves.len()
    );
    assert!(
        ok >= 190,
        "{ok}/200 reached the pre-grasp pose; failures {failures:?}"
    );
    assert_eq!(crashes, 0, "the teacher must not collide");
}
