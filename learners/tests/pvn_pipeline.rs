//! The whole PVN2 pipeline at CI size (under 3 minutes in the test profile on 2 cores): oracle
//! flights, Stage 1, Stage 2 by behaviour cloning and a DAgger round, then closed-loop flights
//! on 200 held-out generated instructions. Stage 1 must learn (held-out visitation loss under
//! 0.6x the uniform distribution's) and the trained policy must succeed on at least 8 points
//! more of the episodes than drif's instruction-blind average baseline. 1,500 flights and
//! Stage 1 steps: at 1,000 the margin depended on the machine's rendering (28.0% against
//! 12.0% on 2026-12-21's VM, 19.5% on 2026-12-23's with Vulkan's lavapipe, a fail by one
//! episode); at 1,500 the same VM gave 33.0% against 12.0%. A rerun on the same directory
//! reads the finished run back, and its saved networks fly the first held-out batch exactly
//! as its evaluation did.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::time::Instant;

use aviary_learners::pipeline::Silent;
use aviary_learners::pvn::config::Pvn2TrainConfig;
use aviary_learners::runs::pvn2::{
    Pvn2EvalPolicy, eval_set, evaluate_policy, load_networks, train_pvn2,
};
use aviary_sim::render::Renderer;
use burn::tensor::Device;

/// The CI-sized configuration: the server's toy preset (`examples/jobs/pvn2-toy.json`, small
/// networks) on more flights, evaluated on more episodes.
fn ci_config() -> Pvn2TrainConfig {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/jobs/pvn2-toy.json");
    let spec: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let mut cfg: Pvn2TrainConfig = serde_json::from_value(spec["config"].clone()).unwrap();
    cfg.seed = spec["seed"].as_u64().unwrap();
    cfg.data.episodes = 1500;
    cfg.stage1_training.steps = 1500;
    cfg.eval.episodes = 200;
    cfg.eval.batch = 25;
    // The random-heading task would double the evaluation; the margin is measured on the
    // default task.
    cfg.eval.random_heading = false;
    cfg
}

#[test]
fn pvn2_learns_to_follow_instructions_better_than_the_instruction_blind_baseline() {
    let t0 = Instant::now();
    let cfg = ci_config();
    let out = std::env::temp_dir().join(format!("aviary-pvn2-ci-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let device = Device::flex();
    let report = train_pvn2(&cfg, &out, &device, &mut Silent).unwrap();
    let first = t0.elapsed().as_secs_f64();
    let base = report.baseline.as_ref().unwrap();
    let oracle = report.oracle.as_ref().unwrap();
    println!("{}", report.markdown());
    println!("{first:.1} s");
    let s1 = &report.stage1;
    assert!(
        s1.held_out_loss_nats < 0.6 * s1.uniform_loss_nats,
        "stage 1 held-out {:.3} vs uniform {:.3}",
        s1.held_out_loss_nats,
        s1.uniform_loss_nats
    );
    assert!(
        report.eval.all.success_rate >= base.all.success_rate + 0.08,
        "student {:.3} vs baseline {:.3}",
        report.eval.all.success_rate,
        base.all.success_rate
    );
    assert!(
        report.eval.all.emd_m < base.all.emd_m,
        "student EMD {:.3} m vs baseline {:.3} m",
        report.eval.all.emd_m,
        base.all.emd_m
    );
    assert!(oracle.all.success_rate >= report.eval.all.success_rate);
    // A rerun reads the finished run back (no training, no flights) ...
    let again = train_pvn2(&cfg, &out, &device, &mut Silent).unwrap();
    assert_eq!(again, report);
    // ... and the networks it saved fly the first held-out batch as its evaluation did.
    let (_, nets) = load_networks(&out, &device).unwrap();
    let mut renderer = Renderer::new().unwrap();
    let batch = cfg.eval.batch;
    let first = evaluate_policy(
        &cfg,
        &mut renderer,
        &eval_set(&cfg, batch),
        Pvn2EvalPolicy::Student(&nets),
        &device,
        &mut |_| {},
    )
    .unwrap();
    assert_eq!(first.results, report.eval.results[..batch]);
    let _ = std::fs::remove_dir_all(&out);
}
