use super::*;

fn env(kind: WorldKind, n: usize, seed: u64, config: VectorEnvConfig) -> VectorEnv {
    match VectorEnv::new(kind, config, n, seed) {
        Ok(e) => e,
        Err(e) => panic!("vector env: {e}"),
    }
}

fn masked() -> VectorEnvConfig {
    VectorEnvConfig {
        mask: true,
        depth: true,
        ..VectorEnvConfig::default()
    }
}

#[test]
fn same_seed_same_batches_bit_for_bit() {
    let run = || {
        let mut e = env(WorldKind::Orchard, 3, 11, masked());
        let mut out = vec![e.reset(&[]).unwrap()];
        let actions: Vec<f32> = (0..3)
            .flat_map(|i| [0.05, 0.01 * i as f32, 0.0, 0.1])
            .collect();
        let mut rewards = Vec::new();
        for _ in 0..5 {
            let t = e.step(&actions).unwrap();
            rewards.extend(t.rewards.iter().map(|r| r.to_bits()));
            out.push(t.observations);
        }
        (out, rewards)
    };
    let (a, ra) = run();
    let (b, rb) = run();
    assert!(a == b, "observations differ between runs of one seed");
    assert_eq!(ra, rb);
    // The sub-environments are different episodes.
    let px = 128 * 96 * 3;
    assert_ne!(a[0].rgb[..px], a[0].rgb[px..2 * px]);
}

#[test]
fn observations_have_the_documented_layout() {
    let mut e = env(WorldKind::ArenaCage, 2, 3, masked());
    let o = e.reset(&[Some(3), Some(40)]).unwrap();
    let (w, h) = e.image_size();
    let pixels = (w * h) as usize;
    assert_eq!(o.rgb.len(), 2 * pixels * 3);
    assert_eq!(o.state.len(), 2 * STATE_NAMES.len());
    assert_eq!(o.instructions.len(), 2);
    let mask = o.mask.as_ref().unwrap();
    assert_eq!(mask.len(), 2 * pixels);
    assert!(mask.iter().all(|&c| c as usize <= CLASS_NAMES.len()));
    assert!(mask.contains(&1), "no ground in view");
    let depth = o.depth.as_ref().unwrap();
    assert!(
        depth
            .iter()
            .zip(mask)
            .all(|(&d, &c)| (c == 0) == (d == 0.0))
    );
    // The state is the episode's: hovering at the flight height, at sim time 0.
    let ep: Vec<&Episode> = e.episodes().collect();
    assert_eq!(ep[1].spec().seed, 40);
    let p = ep[1].pose().position;
    assert_eq!(o.state[13..16], [p[0] as f32, p[1] as f32, p[2] as f32]);
    assert_eq!(o.state[12], 0.0);
    assert_eq!(o.instructions[1], ep[1].observation().instruction.unwrap());
    // Plain settings observe RGB and state only.
    let mut plain = env(WorldKind::ArenaCage, 1, 3, VectorEnvConfig::default());
    let o = plain.reset(&[]).unwrap();
    assert!(o.mask.is_none() && o.depth.is_none());
}

#[test]
fn ended_episodes_reset_on_the_next_step() {
    let mut e = env(WorldKind::ArenaCage, 2, 5, VectorEnvConfig::default());
    e.reset(&[]).unwrap();
    // Sub-environment 0 stops at once (away from the goal: missed); 1 flies on.
    let t = e.step(&[0.0, 0.0, 1.0, 0.3, 0.0, 0.0]).unwrap();
    assert_eq!(t.terminated, [true, false]);
    assert_eq!(t.truncated, [false, false]);
    let ended = t.ended[0].as_ref().unwrap();
    assert_eq!(ended.summary.outcome, Outcome::Missed);
    assert_eq!(ended.summary.seed, 5);
    assert!(t.ended[1].is_none());
    assert!((ended.episode_return - f64::from(t.rewards[0])).abs() < 1e-6);
    // The next step resets it (its action ignored): a new episode at t = 0, reward 0.
    let t = e.step(&[0.5, 0.0, 1.0, 0.3, 0.0, 0.0]).unwrap();
    assert_eq!(t.rewards[0], 0.0);
    assert_eq!(t.terminated, [false, false]);
    assert_eq!(t.observations.state[12], 0.0);
    assert!(t.observations.state[13 + 12] > 0.0);
    let mut seq = SeedSequence::new(5);
    assert_eq!(e.episodes().next().unwrap().spec().seed, seq.advance());
}

#[test]
fn bad_actions_are_refused_before_anything_moves() {
    let mut e = env(WorldKind::Orchard, 2, 1, VectorEnvConfig::default());
    let before = e.reset(&[]).unwrap();
    let err = e
        .step(&[0.0, 0.0, 0.0, 0.0, 0.1, f32::INFINITY, 0.0, 0.0])
        .unwrap_err();
    assert!(err.to_string().contains("actions[1][1]"), "{err}");
    let err = e.step(&[0.0; 3]).unwrap_err();
    assert!(err.to_string().contains("(2, 4)"), "{err}");
    assert!(e.episodes().all(|ep| ep.steps() == 0));
    let err = e.reset(&[Some(1)]).unwrap_err();
    assert!(err.to_string().contains("seed"), "{err}");
    // Still the first observation after the refusals.
    assert!(e.reset(&[Some(1), Some(2)]).unwrap() == before);
}

#[test]
fn zero_increments_hover_in_place() {
    let mut e = env(WorldKind::Orchard, 1, 2, VectorEnvConfig::default());
    let o = e.reset(&[]).unwrap();
    let start = o.state[..3].to_vec();
    let mut last = None;
    for _ in 0..20 {
        last = Some(e.step(&[0.0; 4]).unwrap());
    }
    let t = last.unwrap();
    let drift: f32 = (0..3)
        .map(|i| (t.observations.state[i] - start[i]).powi(2))
        .sum();
    assert!(drift.sqrt() < 0.02, "drifted {} m in 2 s", drift.sqrt());
    assert!((t.observations.state[12] - 2.0).abs() < 1e-4);
    // Standing still earns only the time penalty.
    assert!((t.rewards[0] - RewardConfig::default().per_step as f32).abs() < 1e-3);
}
