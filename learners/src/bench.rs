//! Training throughput behind `aviary bench train`: forward + loss + backward + Adam, on
//! random inputs drawn once, the same protocol as `bench/pytorch_peer.py`.

use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Int, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use crate::LearnError;
use crate::checkpoint::trainable_parameters;
use crate::losses::{bce_with_logits, binned_cross_entropy};
use crate::resnet8::ResNet8Config;
use crate::unet::UNetConfig;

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
    })
}
