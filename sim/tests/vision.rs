//! Episodes that see: batched image observations, and the pipelined loop that overlaps
//! stepping with rendering.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use aviary_proto::{Action, EpisodeSpec, OrchardScenario, PolicySpec, PoseIncrement, WorldSpec};
use aviary_sim::episode::vision::{ImageEpisodes, ImagePolicy, VisionConfig};
use aviary_sim::episode::{Command, Episode};
use aviary_sim::render::{Frame, Renderer};
use aviary_sim::world::ObjectClass;

/// Turns towards the fruit's pixels and creeps forward; searches by yawing when none show.
struct CentroidSeeker;

impl ImagePolicy for CentroidSeeker {
    fn act(&mut self, ep: &Episode, frame: &Frame) -> Command {
        let world = ep.task().world();
        let (mut n, mut sx) = (0usize, 0.0);
        for (i, id) in frame.ids.iter().enumerate() {
            if world
                .object(*id)
                .is_some_and(|o| o.class == ObjectClass::Fruit)
            {
                n += 1;
                sx += (i as u32 % frame.width) as f64 + 0.5;
            }
        }
        let inc = if n > 0 {
            let f = aviary_sim::render::Intrinsics::default().focal();
            PoseIncrement {
                dx: 0.08,
                dyaw: -((sx / n as f64) - 64.0).atan2(f),
                ..Default::default()
            }
        } else {
            PoseIncrement {
                dyaw: 10f64.to_radians(),
                ..Default::default()
            }
        };
        Command::Action(Action::PoseIncrement(inc))
    }
}

fn specs() -> Vec<EpisodeSpec> {
    (0..6)
        .map(|i| {
            EpisodeSpec::new(
                WorldSpec::orchard(if i % 2 == 0 {
                    OrchardScenario::HeadOn
                } else {
                    OrchardScenario::Hidden
                }),
                40 + i,
                PolicySpec::Expert,
            )
        })
        .collect()
}

fn records(pipelined: bool) -> Vec<String> {
    let mut renderer = Renderer::new().unwrap();
    let mut eps = ImageEpisodes::new(&specs(), VisionConfig::default()).unwrap();
    let mut policies: Vec<Box<dyn ImagePolicy>> = (0..6)
        .map(|_| Box::new(CentroidSeeker) as Box<dyn ImagePolicy>)
        .collect();
    if pipelined {
        eps.run_pipelined(&mut renderer, &mut policies).unwrap();
    } else {
        eps.run(&mut renderer, &mut policies).unwrap();
    }
    eps.episodes()
        .iter()
        .map(|e| serde_json::to_string(&e.record()).unwrap())
        .collect()
}

#[test]
fn pipelined_image_episodes_match_lock_step_ones() {
    let a = records(false);
    let b = records(true);
    assert_eq!(a.len(), 6);
    assert!(a == b, "pipelining changed an episode");
    // The seeker reacts to what it sees: head-on episodes end nearer their fruit than they began.
    let eps = ImageEpisodes::new(&specs(), VisionConfig::default()).unwrap();
    for (rec, ep) in a.iter().zip(eps.episodes()).step_by(2) {
        let r: aviary_proto::EpisodeRecord = serde_json::from_str(rec).unwrap();
        let start = ep.summary().goal_distance_m.unwrap();
        let end = r.summary.goal_distance_m.unwrap();
        assert!(
            end < start,
            "moved away: {start} -> {end}: {:?} {:?} t={}",
            r.summary.outcome,
            r.summary.collided_with,
            r.summary.sim_time_s
        );
    }
}
