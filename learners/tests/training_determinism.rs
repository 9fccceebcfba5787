//! Training is deterministic by seed: the same seed and data give the same losses and
//! weights bit for bit, however the CPU kernels split their work between threads (two runs in
//! one process, on 2+ threads, a second run started while another model is being built); and
//! a whole orchard run with synchronous DAgger reproduces its report byte for byte, with two
//! runs competing for the cores so that their learner/worker timings differ.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use aviary_learners::bench::synthetic_flight;
use aviary_learners::lingunet::LingUNetConfig;
use aviary_learners::orchard::config::{EvalConfig, ScenarioMix};
use aviary_learners::orchard::{OrchardTrainConfig, train_orchard};
use aviary_learners::pipeline::Silent;
use aviary_learners::pvn::stage1::{Stage1Config, Stage1Example, Stage1Trainer};
use aviary_learners::tensors::weights_to_bytes;
use aviary_learners::text::Vocabulary;
use aviary_sim::episode::vision::VisionConfig;
use burn::tensor::Device;

fn small() -> Stage1Config {
    Stage1Config {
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
    }
}

fn tensors(bytes: &[u8]) -> Vec<(String, Vec<u8>)> {
    let st = safetensors::SafeTensors::deserialize(bytes).unwrap();
    let mut v: Vec<_> = st
        .tensors()
        .into_iter()
        .map(|(n, t)| (n, t.data().to_vec()))
        .collect();
    v.sort();
    v
}

fn run() -> (Vec<u32>, Vec<(String, Vec<u8>)>) {
    let cfg = small();
    let ep = synthetic_flight();
    let vocab = Vocabulary::build([ep.instruction.as_str()], 1);
    let device = Device::flex();
    let mut t = Stage1Trainer::new(&cfg, vocab.len(), 5, &device);
    let ex = Stage1Example::new(
        &cfg,
        &ep,
        &vocab,
        &VisionConfig::default(),
        &device.autodiff(),
    );
    let losses = (0..4)
        .map(|_| t.train_step(&ex, 1e-3).unwrap().to_bits())
        .collect();
    (losses, tensors(&weights_to_bytes(&t.inference()).unwrap()))
}

#[test]
fn two_stage1_runs_of_a_seed_are_bit_identical() {
    let (la, wa) = run();
    let other = std::thread::spawn(run);
    let (lb, wb) = run();
    let _ = other.join().unwrap();
    assert_eq!(la, lb, "losses differ");
    assert!(wa == wb, "weights differ");
}

/// A CI-sized orchard run: a few head-on and hidden demonstrations, a short imitation and
/// three DAgger rounds.
fn tiny_orchard() -> OrchardTrainConfig {
    let mut c = OrchardTrainConfig::default();
    let mix = ScenarioMix {
        head_on: 0.5,
        hidden: 0.5,
        no_fruit: 0.0,
    };
    c.teacher.episodes = 8;
    c.teacher.batch = 8;
    c.teacher.scenarios = mix.clone();
    c.segmenter.steps = 10;
    c.segmenter.batch = 8;
    c.student.steps = 40;
    c.student.checkpoint_every = 1000;
    c.dagger.learner_steps = 40;
    c.dagger.publish_every = 20;
    c.dagger.episodes_per_round = 3;
    c.dagger.scenarios = mix;
    c.dagger.synchronous = true;
    c.eval = EvalConfig {
        head_on: 2,
        hidden: 1,
        no_fruit: 0,
        per_occlusion_bin: 0,
        batch: 3,
    };
    c
}

#[test]
fn a_synchronous_dagger_run_reproduces_its_report_byte_for_byte() {
    let cfg = tiny_orchard();
    let dir =
        |k: &str| std::env::temp_dir().join(format!("aviary-sync-{k}-{}", std::process::id()));
    let (a, b) = (dir("a"), dir("b"));
    for d in [&a, &b] {
        let _ = std::fs::remove_dir_all(d);
    }
    let run = |out: std::path::PathBuf, cfg: OrchardTrainConfig| {
        move || train_orchard(&cfg, &out, &Device::flex(), &mut Silent).unwrap()
    };
    let other = std::thread::spawn(run(a.clone(), cfg.clone()));
    // The second run starts later, so the two runs' rounds and steps overlap differently.
    std::thread::sleep(std::time::Duration::from_millis(1500));
    let rb = run(b.clone(), cfg.clone())();
    let ra = other.join().unwrap();
    // Versions v0 and v1 are published at steps 40 and 60; each flies one round.
    assert_eq!(ra.dagger_rounds, 2, "one round per published version");
    assert_eq!(rb.dagger_rounds, 2);
    let read = |d: &std::path::Path| std::fs::read(d.join("report.json")).unwrap();
    let (ja, jb) = (read(&a), read(&b));
    assert!(
        ja == jb,
        "reports differ:\n{}\n{}",
        String::from_utf8_lossy(&ja),
        String::from_utf8_lossy(&jb)
    );
    let text = String::from_utf8_lossy(&ja);
    assert!(
        !text.contains("\"seconds\""),
        "wall times belong in timing.json"
    );
    assert!(a.join("timing.json").exists());
    let student = |d: &std::path::Path| {
        let last = aviary_learners::checkpoint::latest(&d.join("student")).unwrap();
        assert!(last.ends_with(aviary_learners::checkpoint::step_name(80)));
        tensors(&std::fs::read(last.join("model.safetensors")).unwrap())
    };
    assert!(student(&a) == student(&b), "final students differ");
    for d in [&a, &b] {
        let _ = std::fs::remove_dir_all(d);
    }
}
