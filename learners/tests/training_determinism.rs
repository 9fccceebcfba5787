//! Training is deterministic by seed: the same seed and data give the same losses and
//! weights bit for bit, however the CPU kernels split their work between threads (two runs in
//! one process, on 2+ threads, a second run started while another model is being built).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use aviary_learners::bench::synthetic_flight;
use aviary_learners::lingunet::LingUNetConfig;
use aviary_learners::orchard::tensors::weights_to_bytes;
use aviary_learners::pvn::stage1::{Stage1Config, Stage1Example, Stage1Trainer};
use aviary_learners::pvn::text::Vocabulary;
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
        },
        embedding: 16,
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
