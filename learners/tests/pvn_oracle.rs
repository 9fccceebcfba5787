//! Oracle data for PVN2: the carrot planner flies rendered `arena-cage` instructions, every
//! step is recorded, and a shard of them round-trips exactly.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use aviary_learners::pvn::oracle_data::{decode_shard, encode_shard, oracle_specs, record_oracle};
use aviary_proto::WorldKind;
use aviary_sim::episode::vision::VisionConfig;
use aviary_sim::render::Renderer;

#[test]
fn oracle_flights_are_recorded_step_by_step_and_round_trip_as_a_shard() {
    let mut renderer =
        Renderer::new().expect("a graphics adapter (./test installs mesa-vulkan-drivers)");
    let vision = VisionConfig::default();
    let (w, h) = (
        vision.intrinsics.width as usize,
        vision.intrinsics.height as usize,
    );
    let specs = oracle_specs(WorldKind::ArenaCage, 40, 4);
    let episodes = record_oracle(&mut renderer, &specs, &vision).unwrap();
    assert_eq!(episodes.len(), 4);
    let successes = episodes.iter().filter(|e| e.success).count();
    assert!(successes >= 3, "the oracle reached {successes}/4 goals");
    for e in &episodes {
        assert!(
            !e.instruction.is_empty() && (1..=2).contains(&e.segments),
            "{e:?}"
        );
        assert!(e.path.len() >= 2);
        assert!(
            e.steps.len() >= 3,
            "episode {}: {} steps",
            e.seed,
            e.steps.len()
        );
        assert!(e.steps.iter().all(|s| s.rgb.len() == w * h * 3));
        // The first frame is taken at the start of the path.
        let p = e.steps[0].pose;
        let d = ((f64::from(p[0]) - e.path[0][0]).hypot(f64::from(p[1]) - e.path[0][1])).abs();
        assert!(d < 0.05, "episode {} starts {d:.3} m from its path", e.seed);
        if e.success {
            assert_eq!(
                e.steps.last().unwrap().action[2],
                1.0,
                "a successful flight ends by stopping"
            );
        }
        // Speeds within the arena's limits.
        assert!(
            e.steps
                .iter()
                .all(|s| (0.0..=0.71).contains(&s.action[0]) && s.action[1].abs() <= 1.01)
        );
    }
    let bytes = encode_shard(&episodes, w, h).unwrap();
    let back = decode_shard(&bytes).unwrap();
    assert_eq!(back, episodes);
    assert!(decode_shard(b"not a shard").is_err());
}
