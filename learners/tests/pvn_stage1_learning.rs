//! PVN2's Stage 1 learns from oracle flights (CI-sized, ~25 s in the test profile): trained on
//! 96 rendered `arena-cage` flights (192 Adam steps, one episode each), its trajectory + goal
//! visitation loss on 16 held-out layouts and instructions must be under 0.6x the uniform
//! distribution's (2 ln 1025 = 13.9 nats) and under 0.7x the untrained network's. Measured
//! here: 6.5 nats held out (untrained 13.9).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::time::Instant;

use aviary_learners::lingunet::LingUNetConfig;
use aviary_learners::pvn::oracle_data::{oracle_specs, record_oracle};
use aviary_learners::pvn::stage1::{Stage1Config, Stage1Example, Stage1Trainer, held_out_loss};
use aviary_learners::text::Vocabulary;
use aviary_proto::WorldKind;
use aviary_sim::episode::vision::VisionConfig;
use aviary_sim::render::Renderer;
use burn::tensor::Device;

#[test]
fn stage1_learns_visitation_from_oracle_flights() {
    let t0 = Instant::now();
    let mut renderer =
        Renderer::new().expect("a graphics adapter (./test installs mesa-vulkan-drivers)");
    let vision = VisionConfig::default();
    let train_eps = record_oracle(
        &mut renderer,
        &oracle_specs(WorldKind::ArenaCage, 1000, 96),
        &vision,
    )
    .unwrap();
    let test_eps = record_oracle(
        &mut renderer,
        &oracle_specs(WorldKind::ArenaCage, 5000, 16),
        &vision,
    )
    .unwrap();
    let vocab = Vocabulary::build(train_eps.iter().map(|e| e.instruction.as_str()), 1);
    let cfg = Stage1Config {
        feature_channels: 8,
        global_cells: 16,
        ego_cells: 32,
        lambda: 0.2,
        lingunet: LingUNetConfig {
            input_channels: 11,
            size: 32,
            levels: 4,
            channels: 16,
            text: 16,
            text_kernels: 8,
            ..Default::default()
        },
        embedding: 16,
        ..Default::default()
    };
    cfg.validate().unwrap();
    let device = Device::flex();
    let mut trainer = Stage1Trainer::new(&cfg, vocab.len(), 3, &device);
    let ad = device.clone().autodiff();
    let train: Vec<Stage1Example> = train_eps
        .iter()
        .map(|e| Stage1Example::new(&cfg, e, &vocab, &vision, &ad))
        .collect();
    let test: Vec<Stage1Example> = test_eps
        .iter()
        .map(|e| Stage1Example::new(&cfg, e, &vocab, &vision, &device))
        .collect();
    let untrained = held_out_loss(&trainer.inference(), &cfg, &test).unwrap();
    let steps = 2 * train.len();
    let mut losses = Vec::new();
    for i in 0..steps {
        losses.push(trainer.train_step(&train[i % train.len()], 1e-3).unwrap());
    }
    let trained = held_out_loss(&trainer.inference(), &cfg, &test).unwrap();
    let uniform = 2.0 * ((32 * 32 + 1) as f64).ln();
    println!(
        "stage 1: held-out loss {trained:.3} nats (untrained {untrained:.3}, uniform {uniform:.3}); train first {:.3} last {:.3}; {steps} steps, {:.1} s",
        losses[0],
        losses[losses.len() - 1],
        t0.elapsed().as_secs_f64()
    );
    assert!(
        trained < 0.6 * uniform,
        "held-out {trained:.3} vs uniform {uniform:.3}"
    );
    assert!(
        trained < 0.7 * untrained,
        "held-out {trained:.3} vs untrained {untrained:.3}"
    );
}
