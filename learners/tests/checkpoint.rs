//! Checkpoints: exact round trips, exact resumption, Python interoperability and clear errors.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Int, Tensor, TensorData};

use aviary_learners::checkpoint::{self, Architecture, CheckpointConfig};
use aviary_learners::grounding::crop_embedding::CropEmbedding;
use aviary_learners::grounding::phrase_embedding::PhraseEmbedding;
use aviary_learners::losses::binned_cross_entropy;
use aviary_learners::pvn::control::ControlNet;
use aviary_learners::pvn::stage1::{Stage1Config, Stage1Trainer, load_stage1};
use aviary_learners::resnet8::{ResNet8, ResNet8Config};
use aviary_learners::runs::pvn2::load_control;
use aviary_learners::text::Vocabulary;
use aviary_learners::unet::UNetConfig;

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("aviary-ckpt-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn input(device: &Device) -> Tensor<4> {
    let v: Vec<f32> = (0..2 * 4 * 64 * 64)
        .map(|i| ((i as f32) * 0.013).sin())
        .collect();
    Tensor::from_data(TensorData::new(v, [2, 4, 64, 64]), device)
}

fn bits(t: Tensor<2>) -> Vec<u32> {
    t.into_data()
        .try_to_vec::<f32>()
        .unwrap()
        .iter()
        .map(|v| v.to_bits())
        .collect()
}

#[test]
fn weights_round_trip_bit_for_bit() {
    let device = Device::flex();
    let cfg = ResNet8Config::default();
    let a = aviary_learners::seeded_init::seeded(&device, 1, |d| cfg.init(d));
    let dir = tmp("roundtrip").join(checkpoint::step_name(0));
    checkpoint::save(
        &dir,
        &CheckpointConfig::new(Architecture::of(&cfg).unwrap(), 0),
        &a,
        None,
    )
    .unwrap();
    let loaded = checkpoint::load_config(&dir).unwrap();
    assert_eq!(loaded.model, Architecture::of(&cfg).unwrap());
    let b = checkpoint::load_weights(&dir, cfg.init(&device), false).unwrap();
    assert_eq!(
        bits(a.forward(input(&device))),
        bits(b.forward(input(&device)))
    );
}

fn train_steps(
    model: ResNet8,
    optim: &mut burn::optim::ModuleOptimizer,
    steps: usize,
    device: &Device,
) -> ResNet8 {
    let x = input(device);
    let y = Tensor::<2, Int>::from_data(
        TensorData::new(
            (0..36).map(|i| (i * 7 % 100) as i64).collect::<Vec<_>>(),
            [2, 18],
        ),
        device,
    );
    let mut m = model;
    for _ in 0..steps {
        let loss = binned_cross_entropy(m.forward(x.clone()), y.clone());
        let grads = GradientsParams::from_grads(loss.backward(), &m);
        m = optim.step(1e-3, m, grads);
    }
    m
}

#[test]
fn resuming_from_a_checkpoint_continues_exactly() {
    let device = Device::flex().autodiff();
    let cfg = ResNet8Config::default();
    let mut optim = AdamConfig::new().init();
    let m = train_steps(
        aviary_learners::seeded_init::seeded(&device, 2, |d| cfg.init(d)),
        &mut optim,
        3,
        &device,
    );
    let dir = tmp("resume").join(checkpoint::step_name(3));
    let bytes = optim.to_record().into_bytes().unwrap().to_vec();
    checkpoint::save(
        &dir,
        &CheckpointConfig::new(Architecture::of(&cfg).unwrap(), 3),
        &m,
        Some(bytes),
    )
    .unwrap();
    let straight = train_steps(m, &mut optim, 2, &device);

    let resumed_model = checkpoint::load_weights(&dir, cfg.init(&device), true).unwrap();
    let record = burn::optim::OptimizerRecord::from_bytes(burn::tensor::Bytes::from_bytes_vec(
        checkpoint::load_optimizer(&dir).unwrap().unwrap(),
    ))
    .unwrap();
    let mut resumed_optim = AdamConfig::new().init().load_record(record);
    let resumed = train_steps(resumed_model, &mut resumed_optim, 2, &device);

    let plain = Device::flex();
    let a = straight.into_device_like(&plain);
    let b = resumed.into_device_like(&plain);
    assert_eq!(
        bits(a.forward(input(&plain))),
        bits(b.forward(input(&plain))),
        "resumed training diverged"
    );
}

trait IntoDevice {
    fn into_device_like(self, device: &Device) -> Self;
}

impl IntoDevice for ResNet8 {
    fn into_device_like(self, device: &Device) -> Self {
        self.fork(device)
    }
}

#[test]
fn corrupt_truncated_and_foreign_checkpoints_are_refused_clearly() {
    let device = Device::flex();
    let cfg = ResNet8Config::default();
    let root = tmp("corrupt");
    let dir = root.join(checkpoint::step_name(1));
    checkpoint::save(
        &dir,
        &CheckpointConfig::new(Architecture::of(&cfg).unwrap(), 1),
        &aviary_learners::seeded_init::seeded(&device, 3, |d| cfg.init(d)),
        None,
    )
    .unwrap();
    assert_eq!(checkpoint::latest(&root).as_deref(), Some(dir.as_path()));

    let weights = dir.join("model.safetensors");
    let original = std::fs::read(&weights).unwrap();
    std::fs::write(&weights, &original[..original.len() / 2]).unwrap();
    let e = checkpoint::load_config(&dir).unwrap_err().to_string();
    assert!(
        e.contains("model.safetensors") && e.contains("truncated"),
        "{e}"
    );

    let mut flipped = original.clone();
    let last = flipped.len() - 10;
    flipped[last] ^= 0xff;
    std::fs::write(&weights, &flipped).unwrap();
    let e = checkpoint::load_config(&dir).unwrap_err().to_string();
    assert!(e.contains("checksum"), "{e}");

    std::fs::write(&weights, &original).unwrap();
    checkpoint::load_config(&dir).unwrap();
    let e = checkpoint::load_weights(&dir, UNetConfig::default().init(&device), false)
        .unwrap_err()
        .to_string();
    assert!(e.contains("another architecture"), "{e}");

    let cfg_path = dir.join("config.json");
    let text = std::fs::read_to_string(&cfg_path)
        .unwrap()
        .replace("\"version\": 1", "\"version\": 99");
    std::fs::write(&cfg_path, text).unwrap();
    let e = checkpoint::load_config(&dir).unwrap_err().to_string();
    assert!(e.contains("version 99"), "{e}");
    std::fs::write(&cfg_path, "{not json").unwrap();
    assert!(
        checkpoint::load_config(&dir)
            .unwrap_err()
            .to_string()
            .contains("not a checkpoint config")
    );
}

/// The weights load in Python's `safetensors` with the names and shapes the docs list.
#[test]
fn checkpoints_load_in_python_safetensors() {
    // The Python environment `./test` creates (never skipped: a missing one fails with the
    // command that makes it).
    let python = std::env::var_os("AVIARY_PYTHON")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| {
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/python/bin/python")
        });
    let probe = std::process::Command::new(&python)
        .args(["-c", "import safetensors.numpy, numpy"])
        .status();
    assert!(
        probe.is_ok_and(|s| s.success()),
        "{} with safetensors and numpy is missing: run ./test, which creates it from \
         tests/python/requirements.txt",
        python.display()
    );
    let device = Device::flex();
    for arch in [
        Architecture::of(&ResNet8Config::default()).unwrap(),
        Architecture::of(&UNetConfig::default()).unwrap(),
        Architecture::of(&Stage1Config::default()).unwrap(),
        Architecture::fixed(ControlNet::ARCHITECTURE),
        Architecture::fixed(CropEmbedding::ARCHITECTURE),
        Architecture::fixed(PhraseEmbedding::ARCHITECTURE),
    ] {
        let dir = tmp("python").join(arch.name());
        let ck = CheckpointConfig::new(arch.clone(), 0);
        let names = match arch.name() {
            "resnet8" => {
                let m = aviary_learners::seeded_init::seeded(&device, 4, |d| {
                    arch.config::<ResNet8Config>().unwrap().init(d)
                });
                checkpoint::save(&dir, &ck, &m, None).unwrap();
                checkpoint::tensor_names(&m)
            }
            "unet" => {
                let m = aviary_learners::seeded_init::seeded(&device, 5, |d| {
                    arch.config::<UNetConfig>().unwrap().init(d)
                });
                checkpoint::save(&dir, &ck, &m, None).unwrap();
                checkpoint::tensor_names(&m)
            }
            "pvn2-stage1" => {
                let m = aviary_learners::seeded_init::seeded(&device, 6, |d| {
                    arch.config::<Stage1Config>().unwrap().init(40, d)
                });
                checkpoint::save(&dir, &ck, &m, None).unwrap();
                checkpoint::tensor_names(&m)
            }
            "pvn2-control" => {
                let m = aviary_learners::seeded_init::seeded(&device, 7, ControlNet::new);
                checkpoint::save(&dir, &ck, &m, None).unwrap();
                checkpoint::tensor_names(&m)
            }
            "crop-embedding" => {
                let m = aviary_learners::seeded_init::seeded(&device, 8, CropEmbedding::new);
                checkpoint::save(&dir, &ck, &m, None).unwrap();
                checkpoint::tensor_names(&m)
            }
            "phrase-embedding" => {
                let m = aviary_learners::seeded_init::seeded(&device, 9, PhraseEmbedding::new);
                checkpoint::save(&dir, &ck, &m, None).unwrap();
                checkpoint::tensor_names(&m)
            }
            other => panic!("no case for architecture {other}"),
        };
        let script = "import json, sys, safetensors.numpy as s\nt = s.load_file(sys.argv[1])\nprint(json.dumps({k: list(v.shape) for k, v in t.items()}))";
        let out = std::process::Command::new(&python)
            .args([
                "-c",
                script,
                dir.join("model.safetensors").to_str().unwrap(),
            ])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let py: std::collections::BTreeMap<String, Vec<usize>> =
            serde_json::from_slice(&out.stdout).unwrap();
        let ours: std::collections::BTreeMap<String, Vec<usize>> = names.into_iter().collect();
        assert_eq!(py, ours);
        assert!(!py.is_empty());
        assert!(
            py.keys().any(|k| [
                "stem.weight",
                "enc1.a.weight",
                "lingunet.",
                "body.",
                "conv1.",
                "fc1."
            ]
            .iter()
            .any(|p| k.starts_with(p))),
            "{:?}",
            py.keys()
        );
    }
}

/// Asserts that two checkpoints' `model.safetensors` hold the same tensors, bit for bit.
fn same_tensors(a: &std::path::Path, b: &std::path::Path) {
    let (ba, bb) = (
        std::fs::read(a.join("model.safetensors")).unwrap(),
        std::fs::read(b.join("model.safetensors")).unwrap(),
    );
    let (ta, tb) = (
        safetensors::SafeTensors::deserialize(&ba).unwrap(),
        safetensors::SafeTensors::deserialize(&bb).unwrap(),
    );
    let mut names: Vec<String> = ta.names().into_iter().map(String::from).collect();
    names.sort();
    let mut other: Vec<String> = tb.names().into_iter().map(String::from).collect();
    other.sort();
    assert_eq!(names, other);
    for n in &names {
        let (x, y) = (ta.tensor(n).unwrap(), tb.tensor(n).unwrap());
        assert_eq!(x.shape(), y.shape(), "{n}");
        assert!(x.data() == y.data(), "{n}: the values differ");
    }
}

/// PVN2's Stage 1 checkpoint (with its vocabulary) and Stage 2 checkpoint round-trip bit for
/// bit: loading and saving again gives the same weight bytes, and the vocabulary comes back.
#[test]
fn pvn2_checkpoints_round_trip_bit_identically() {
    let device = Device::flex();
    let cfg = Stage1Config::default();
    let vocab = Vocabulary::build(["go straight and stop before the planter", "turn left"], 1);
    let trainer = Stage1Trainer::new(&cfg, vocab.len(), 9, &device);
    let a = tmp("pvn-a");
    trainer
        .save(&a, &vocab, serde_json::json!({"note": 1}))
        .unwrap();
    let (cfg2, model, vocab2, _) = load_stage1(&a, &device).unwrap();
    assert_eq!(cfg2, cfg);
    assert_eq!(vocab2.words, vocab.words);
    assert_eq!(
        vocab2.encode("turn left at the zebra"),
        vocab.encode("turn left at the zebra")
    );
    let b = tmp("pvn-b");
    checkpoint::save(
        &b,
        &CheckpointConfig::new(Architecture::of(&cfg).unwrap(), 0),
        &model,
        None,
    )
    .unwrap();
    same_tensors(&a, &b);

    let net = aviary_learners::seeded_init::seeded(&device, 10, ControlNet::new);
    let c = tmp("pvn-c");
    let ck = CheckpointConfig::new(Architecture::fixed(ControlNet::ARCHITECTURE), 5);
    checkpoint::save(&c, &ck, &net, None).unwrap();
    let loaded = load_control(&c, &device).unwrap();
    let d = tmp("pvn-d");
    checkpoint::save(&d, &ck, &loaded, None).unwrap();
    same_tensors(&c, &d);
    // A Stage 2 checkpoint is not a Stage 1 one.
    assert!(load_stage1(&c, &device).is_err());
}
