//! The orchard learner learns: a CI-sized run (about a minute of training on a small teacher
//! dataset, head-on fruit; ~3.5 minutes with the evaluations in the test profile on 2 cores)
//! must beat an untrained network and the naive baseline in closed loop, with held-out
//! cross-entropy well below uniform guessing and a U-Net IoU of at least 0.8 on held-out
//! frames. Measured (AMD EPYC VM, 2026-12-18, synchronous DAgger with 3 rounds): IoU 0.89,
//! cross-entropy 1.62 nats (uniform 4.61), head-on success 15/32 against the baseline's 5/32;
//! DAgger now runs 2 rounds.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use aviary_learners::orchard::config::{EvalConfig, ScenarioMix};
use aviary_learners::orchard::pipeline::{EvalPolicy, evaluate_policy, load_networks};
use aviary_learners::orchard::policy::Networks;
use aviary_learners::orchard::{OrchardTrainConfig, train_orchard};
use aviary_learners::pipeline::Silent;
use aviary_sim::render::Renderer;
use burn::tensor::Device;

fn ci_config() -> OrchardTrainConfig {
    let mut c = OrchardTrainConfig::default();
    let head_on = ScenarioMix {
        head_on: 1.0,
        hidden: 0.0,
        no_fruit: 0.0,
    };
    c.teacher.episodes = 64;
    c.teacher.batch = 32;
    c.teacher.scenarios = head_on.clone();
    c.segmenter.steps = 150;
    c.student.steps = 1000;
    c.student.checkpoint_every = 1000;
    c.dagger.learner_steps = 200;
    c.dagger.publish_every = 100;
    c.dagger.episodes_per_round = 16;
    c.dagger.scenarios = head_on;
    c.eval = EvalConfig {
        head_on: 32,
        hidden: 0,
        no_fruit: 0,
        per_occlusion_bin: 0,
        batch: 32,
    };
    c
}

#[test]
fn a_minute_of_training_beats_the_untrained_network_and_the_naive_baseline() {
    let cfg = ci_config();
    let out = std::env::temp_dir().join(format!("aviary-orchard-ci-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let device = Device::flex();
    let report = train_orchard(&cfg, &out, &device, &mut Silent).unwrap();
    let uniform = (100f64).ln();
    eprintln!(
        "held-out {:?}, IoU {:?}, teacher {}/{}",
        report.held_out, report.segmenter_iou, report.teacher_successes, report.teacher_episodes
    );
    assert!(
        report.held_out.cross_entropy < 0.6 * uniform,
        "held-out cross-entropy {} vs uniform {uniform}",
        report.held_out.cross_entropy
    );
    assert!(report.dagger_rounds >= 1, "no DAgger round came back");
    let iou = report.segmenter_iou.unwrap_or(0.0);
    assert!(iou >= 0.8, "U-Net IoU on held-out frames {iou}");

    let mut renderer = Renderer::new().unwrap();
    let student = report.eval.head_on.success_rate;
    let baseline = evaluate_policy(
        &cfg,
        &mut renderer,
        EvalPolicy::Baseline,
        "baseline",
        &device,
    )
    .unwrap()
    .head_on
    .success_rate;
    let (_, trained, _) = load_networks(&out, &device).unwrap();
    let untrained_nets = Networks {
        segmenter: aviary_learners::seeded_init::seeded(&device, 1, |d| {
            cfg.segmenter.model.init(d)
        }),
        student: aviary_learners::seeded_init::seeded(&device, 2, |d| cfg.student.model.init(d)),
        ..trained
    };
    // An untrained student almost never reaches the fruit and flies its episodes to the time
    // limit, the slowest of the three evaluations: a third of them shows it.
    let mut few = cfg.clone();
    few.eval.head_on = 12;
    few.eval.batch = 12;
    let untrained = evaluate_policy(
        &few,
        &mut renderer,
        EvalPolicy::Student(&untrained_nets),
        "untrained",
        &device,
    )
    .unwrap()
    .head_on
    .success_rate;
    eprintln!(
        "closed-loop head-on success: student {student}, baseline {baseline}, untrained {untrained}"
    );
    assert!(
        student > untrained,
        "student {student} vs untrained {untrained}"
    );
    assert!(
        student > baseline,
        "student {student} vs baseline {baseline}"
    );
    let _ = std::fs::remove_dir_all(&out);
}
