//! Training throughput behind `aviary bench train`: forward + loss + backward + Adam, on
//! random inputs drawn once, the same protocol as `bench/pytorch_peer.py` (ResNet8, U-Net,
//! LingUNet and PVN2's whole Stage 1 step).

use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Int, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use crate::LearnError;
use crate::checkpoint::trainable_parameters;
use crate::lingunet::LingUNetConfig;
use crate::losses::{bce_with_logits, binned_cross_entropy};
use crate::pvn::oracle_data::{OracleEpisode, OracleStep};
use crate::pvn::stage1::{Stage1Config, Stage1Example, Stage1Trainer};
use crate::pvn::visitation::soft_cross_entropy;
use crate::resnet8::ResNet8Config;
use crate::text::Vocabulary;
use crate::unet::UNetConfig;
use aviary_sim::episode::vision::VisionConfig;

/// Results, as printed by `aviary bench train --json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainBenchReport {
    /// ResNet8, batch 32 of 4x64x64, training samples per second.
    pub resnet8_64x64_batch32_samples_per_s: f64,
    /// ResNet8, batch 32 of 4x96x128 (the renderer's size), training samples per second.
    pub resnet8_128x96_batch32_samples_per_s: f64,
    /// U-Net, batch 16 of 3x64x64, training samples per second.
    pub unet_64x64_batch16_samples_per_s: f64,
    /// The backend (device) measured.
    pub backend: String,
    /// ResNet8 64x64 inference latency at batch 1, milliseconds.
    pub resnet8_64x64_latency_batch1_ms: f64,
    /// ResNet8 128x96 inference latency at batch 1, milliseconds.
    pub resnet8_128x96_latency_batch1_ms: f64,
    /// U-Net 64x64 inference latency at batch 1, milliseconds.
    pub unet_64x64_latency_batch1_ms: f64,
    /// Trainable parameters of ResNet8 at 64x64.
    pub resnet8_64x64_params: usize,
    /// Trainable parameters of ResNet8 at 128x96.
    pub resnet8_128x96_params: usize,
    /// Trainable parameters of the U-Net.
    pub unet_params: usize,
    /// Threads available to the CPU backend.
    pub threads: usize,
    /// LingUNet at drif's sizes (35 x 64 x 64 maps, 5 levels of 48 channels), batch 10 (one
    /// flight's steps), soft cross-entropy of both outputs: maps per second.
    pub lingunet_64x64_batch10_maps_per_s: f64,
    /// PVN2's whole Stage 1 training step at drif's sizes on a 10-frame 128x96 flight (feature
    /// net, projection onto the 32x32 global map, leaky integrator, egocentric 64x64 maps,
    /// instruction LSTM, LingUNet, both losses, backward, Adam): frames per second.
    pub pvn2_stage1_frames_per_s: f64,
    /// Trainable parameters of the LingUNet.
    pub lingunet_params: usize,
    /// LingUNet inference latency on one 35 x 64 x 64 map and its sentence embedding, ms.
    pub lingunet_64x64_latency_batch1_ms: f64,
    /// Stage 1 inference latency on a one-frame flight (feature net on a 128x96 frame,
    /// projection, integrator, egocentric map, instruction LSTM, LingUNet), ms.
    pub pvn2_stage1_latency_batch1_ms: f64,
    /// Trainable parameters of Stage 1 (feature net, text encoder, LingUNet).
    pub pvn2_stage1_params: usize,
    /// The path aviary's own kernels took (`avx512`, `avx2` or `portable`:
    /// [`crate::kernels::simd_level`]).
    pub kernels: String,
    /// The CPU measured: its model name and the vector features that decide the kernels'
    /// paths (those of `avx512f`, `avx512bw`, `avx512vl`, `avx512_bf16`, `avx2`, `fma` it has).
    pub cpu: String,
}

/// The CPU's model name and its vector features, as `/proc/cpuinfo` gives them (Linux), or
/// the architecture alone elsewhere.
pub fn cpu_description() -> String {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let field = |name: &str| {
        info.lines()
            .find(|l| l.split(':').next().is_some_and(|k| k.trim() == name))
            .and_then(|l| l.split_once(':'))
            .map(|(_, v)| v.trim().to_string())
    };
    let model = field("model name").unwrap_or_else(|| std::env::consts::ARCH.to_string());
    let flags = field("flags").unwrap_or_default();
    let have: Vec<&str> = [
        "avx512f",
        "avx512bw",
        "avx512vl",
        "avx512_bf16",
        "avx2",
        "fma",
    ]
    .into_iter()
    .filter(|f| flags.split_whitespace().any(|x| x == *f))
    .collect();
    if have.is_empty() {
        model
    } else {
        format!("{model} ({})", have.join(" "))
    }
}

/// Frames of the synthetic flight of the Stage 1 benchmark.
pub const STAGE1_FLIGHT_FRAMES: usize = 10;

/// LingUNet training throughput (maps per second) on `device` over at least `seconds`.
pub fn lingunet_train(device: &Device, seconds: f64) -> f64 {
    let ad = device.clone().autodiff();
    let cfg = LingUNetConfig::default();
    let mut model = cfg.init(&ad);
    let mut optim = AdamConfig::new().init();
    let (b, n) = (STAGE1_FLIGHT_FRAMES, cfg.size);
    let x = Tensor::<4>::from_data(
        TensorData::new(
            noise(b * cfg.input_channels * n * n, 7),
            [b, cfg.input_channels, n, n],
        ),
        &ad,
    );
    let t = Tensor::<2>::from_data(TensorData::new(noise(b * cfg.text, 8), [b, cfg.text]), &ad);
    let target = |seed| {
        let v = noise(b * (n * n + 1), seed);
        let y = Tensor::<2>::from_data(TensorData::new(v, [b, n * n + 1]), &ad);
        let s = y.clone().sum_dim(1);
        y.div(s)
    };
    let (yt, yg) = (target(9), target(10));
    rate(seconds, || {
        let out = model.forward(x.clone(), t.clone());
        let loss = soft_cross_entropy(out.trajectory, yt.clone())
            + soft_cross_entropy(out.goal, yg.clone());
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = optim.step(1e-3, model.clone(), grads);
        b
    })
}

fn lingunet_latency(device: &Device, seconds: f64) -> f64 {
    let cfg = LingUNetConfig::default();
    let model = cfg.init(device);
    let n = cfg.size;
    let x = Tensor::<4>::from_data(
        TensorData::new(
            noise(cfg.input_channels * n * n, 12),
            [1, cfg.input_channels, n, n],
        ),
        device,
    );
    let t = Tensor::<2>::from_data(TensorData::new(noise(cfg.text, 13), [1, cfg.text]), device);
    latency(seconds, || {
        let out = model.forward(x.clone(), t.clone());
        let _ = (out.trajectory.into_data(), out.goal.into_data());
    })
}

fn stage1_latency(device: &Device, seconds: f64) -> f64 {
    let cfg = Stage1Config::default();
    let mut ep = synthetic_flight();
    ep.steps.truncate(1);
    let vocab = Vocabulary::build([ep.instruction.as_str()], 1);
    let model = Stage1Trainer::new(&cfg, vocab.len(), 1, device).inference();
    let ex = Stage1Example::new(&cfg, &ep, &vocab, &VisionConfig::default(), device);
    latency(seconds, || {
        let out = model.forward(
            &cfg,
            &ex.observations,
            &ex.geometry,
            ex.start_pose,
            &ex.words,
        );
        let _ = (out.trajectory.into_data(), out.goal.into_data());
    })
}

/// A synthetic 10-step flight across the 4.7 m arena (noise frames, a straight path).
pub fn synthetic_flight() -> OracleEpisode {
    let rgb = noise(STAGE1_FLIGHT_FRAMES * 128 * 96 * 3, 11);
    let steps = (0..STAGE1_FLIGHT_FRAMES)
        .map(|k| {
            let d = 0.2 * k as f32;
            OracleStep {
                rgb: rgb[k * 128 * 96 * 3..(k + 1) * 128 * 96 * 3]
                    .iter()
                    .map(|v| (v * 255.0) as u8)
                    .collect(),
                pose: [1.0 + d, 1.0 + d, 1.0, std::f32::consts::FRAC_PI_4, 0.0, 0.0],
                action: [0.5, 0.0, 0.0],
            }
        })
        .collect();
    OracleEpisode {
        seed: 0,
        instruction: "go straight towards the tree and stop before reaching it".into(),
        segments: 1,
        path: vec![[1.0, 1.0], [3.5, 3.5]],
        success: true,
        bounds_min: [0.0, 0.0],
        bounds_max: [4.7, 4.7],
        landmarks: vec![crate::pvn::oracle_data::LandmarkLabel {
            class: 0,
            position: [3.8, 3.8],
            radius: 0.2,
        }],
        mentioned: vec![0],
        steps,
    }
}

/// Stage 1 training throughput (frames per second) on `device` over at least `seconds`, and
/// Stage 1's trainable parameter count.
pub fn stage1_train(device: &Device, seconds: f64) -> (f64, usize) {
    let cfg = Stage1Config::default();
    let ep = synthetic_flight();
    let vocab = Vocabulary::build([ep.instruction.as_str()], 1);
    let mut trainer = Stage1Trainer::new(&cfg, vocab.len(), 1, device);
    let vision = VisionConfig::default();
    let ad = device.clone().autodiff();
    let ex = Stage1Example::new(&cfg, &ep, &vocab, &vision, &ad);
    let params = trainable_parameters(&trainer.inference());
    let r = rate(seconds, || {
        let _ = trainer.train_step(&ex, 1e-3);
        STAGE1_FLIGHT_FRAMES
    });
    (r, params)
}

/// Deterministic pseudo-random floats in [0, 1) (benchmark inputs only).
fn noise(n: usize, seed: u64) -> Vec<f32> {
    let mut s = seed ^ 0x9E37_79B9_7F4A_7C15;
    (0..n)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 40) as f32) / (1u64 << 24) as f32
        })
        .collect()
}

/// Runs `step` (which returns samples processed) for at least `seconds` after 3 warm-ups.
fn rate(seconds: f64, mut step: impl FnMut() -> usize) -> f64 {
    for _ in 0..3 {
        step();
    }
    let (t0, mut n, mut steps) = (Instant::now(), 0usize, 0usize);
    while t0.elapsed().as_secs_f64() < seconds || steps < 5 {
        n += step();
        steps += 1;
    }
    n as f64 / t0.elapsed().as_secs_f64()
}

fn resnet_train(cfg: &ResNet8Config, device: &Device, seconds: f64) -> f64 {
    let ad = device.clone().autodiff();
    let mut model = cfg.init(&ad);
    let mut optim = AdamConfig::new().init();
    let (b, h, w) = (32, cfg.height, cfg.width);
    let x = Tensor::<4>::from_data(TensorData::new(noise(b * 4 * h * w, 1), [b, 4, h, w]), &ad);
    let labels: Vec<i64> = noise(b * 18, 2)
        .iter()
        .map(|v| (v * 100.0) as i64)
        .collect();
    let y = Tensor::<2, Int>::from_data(TensorData::new(labels, [b, 18]), &ad);
    rate(seconds, || {
        let loss = binned_cross_entropy(model.forward(x.clone()), y.clone());
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = optim.step(1e-3, model.clone(), grads);
        b
    })
}

fn unet_train(device: &Device, seconds: f64) -> f64 {
    let ad = device.clone().autodiff();
    let mut model = UNetConfig::default().init(&ad);
    let mut optim = AdamConfig::new().init();
    let b = 16;
    let x = Tensor::<4>::from_data(
        TensorData::new(noise(b * 3 * 64 * 64, 3), [b, 3, 64, 64]),
        &ad,
    );
    let t: Vec<f32> = noise(b * 64 * 64, 4)
        .iter()
        .map(|v| if *v > 0.8 { 1.0 } else { 0.0 })
        .collect();
    let y = Tensor::<4>::from_data(TensorData::new(t, [b, 1, 64, 64]), &ad);
    rate(seconds, || {
        let loss = bce_with_logits(model.forward(x.clone()), y.clone());
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = optim.step(1e-3, model.clone(), grads);
        b
    })
}

/// Milliseconds per call of `f` after warm-up.
fn latency(seconds: f64, mut f: impl FnMut()) -> f64 {
    for _ in 0..3 {
        f();
    }
    let (t0, mut n) = (Instant::now(), 0usize);
    while t0.elapsed().as_secs_f64() < seconds || n < 10 {
        f();
        n += 1;
    }
    1000.0 * t0.elapsed().as_secs_f64() / n as f64
}

/// Runs the benchmark on `device` (labelled `backend`), at least `seconds` per measurement.
pub fn bench_train(
    device: &Device,
    backend: &str,
    seconds: f64,
) -> Result<TrainBenchReport, LearnError> {
    let small = ResNet8Config::default();
    let large = ResNet8Config::renderer_size();
    let r64 = resnet_train(&small, device, seconds);
    let r128 = resnet_train(&large, device, seconds);
    let u64 = unet_train(device, seconds);
    let lat = |cfg: &ResNet8Config| {
        let m = cfg.init(device);
        let x = Tensor::<4>::from_data(
            TensorData::new(
                noise(4 * cfg.height * cfg.width, 5),
                [1, 4, cfg.height, cfg.width],
            ),
            device,
        );
        latency(seconds / 3.0, || {
            let _ = m.forward(x.clone()).into_data();
        })
    };
    let unet = UNetConfig::default().init(device);
    let ux = Tensor::<4>::from_data(
        TensorData::new(noise(3 * 64 * 64, 6), [1, 3, 64, 64]),
        device,
    );
    let unet_lat = latency(seconds / 3.0, || {
        let _ = unet.forward(ux.clone()).into_data();
    });
    let (stage1, stage1_params) = stage1_train(device, seconds);
    Ok(TrainBenchReport {
        resnet8_64x64_batch32_samples_per_s: r64,
        resnet8_128x96_batch32_samples_per_s: r128,
        unet_64x64_batch16_samples_per_s: u64,
        backend: backend.to_string(),
        resnet8_64x64_latency_batch1_ms: lat(&small),
        resnet8_128x96_latency_batch1_ms: lat(&large),
        unet_64x64_latency_batch1_ms: unet_lat,
        resnet8_64x64_params: trainable_parameters(&small.init(device)),
        resnet8_128x96_params: trainable_parameters(&large.init(device)),
        unet_params: trainable_parameters(&unet.clone().no_grad()),
        threads: rayon::current_num_threads(),
        lingunet_64x64_batch10_maps_per_s: lingunet_train(device, seconds),
        pvn2_stage1_frames_per_s: stage1,
        lingunet_params: trainable_parameters(&LingUNetConfig::default().init(device)),
        pvn2_stage1_params: stage1_params,
        lingunet_64x64_latency_batch1_ms: lingunet_latency(device, seconds / 3.0),
        pvn2_stage1_latency_batch1_ms: stage1_latency(device, seconds / 3.0),
        kernels: crate::kernels::simd_level::active().name().to_string(),
        cpu: cpu_description(),
    })
}
