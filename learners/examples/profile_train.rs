//! Runs training steps of one network and prints forward / backward / optimizer times and the
//! minimum and median step time, for profiling
//! (`perf record -g target/release/examples/profile_train unet 20`).
//!
//! Usage: `profile_train [resnet8|resnet8-128x96|unet] [steps]` or
//! `profile_train [lingunet|stage1] [seconds]`.

use std::time::Instant;

use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Int, Tensor, TensorData};

use aviary_learners::losses::{bce_with_logits, binned_cross_entropy};
use aviary_learners::resnet8::ResNet8Config;
use aviary_learners::unet::UNetConfig;

/// Pseudo-random inputs in [0, 1): constant inputs make every max-pool and ReLU decision the
/// same and flatter the timings.
fn noise(n: usize) -> Vec<f32> {
    let mut s = 0x9E37_79B9_7F4A_7C15u64;
    (0..n)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 40) as f32) / (1u64 << 24) as f32
        })
        .collect()
}

/// Step timings.
#[derive(Default)]
struct Timings {
    totals: Vec<f64>,
}

impl Timings {
    fn record(&mut self, i: usize, t0: Instant, fwd: f64, bwd: f64) {
        let total = t0.elapsed().as_secs_f64();
        if i >= 3 {
            self.totals.push(total);
        }
        if i.is_multiple_of(10) {
            println!(
                "step {i:3}: forward {:6.1} ms, backward {:6.1} ms, optimizer {:5.1} ms",
                fwd * 1e3,
                (bwd - fwd) * 1e3,
                (total - bwd) * 1e3
            );
        }
    }

    fn summary(mut self) {
        self.totals.sort_by(f64::total_cmp);
        if let (Some(min), Some(med)) =
            (self.totals.first(), self.totals.get(self.totals.len() / 2))
        {
            println!(
                "step time over {} steps: min {:.1} ms, median {:.1} ms",
                self.totals.len(),
                min * 1e3,
                med * 1e3
            );
        }
    }
}

fn main() {
    let which = std::env::args().nth(1).unwrap_or_else(|| "resnet8".into());
    let steps: usize = std::env::args()
        .nth(2)
        .and_then(|s| s.parse().ok())
        .unwrap_or(20);
    if which == "lingunet" || which == "stage1" {
        // Whole-step throughput only (the bench's own loops), for `perf record`.
        let seconds = steps as f64;
        let flex = Device::flex();
        if which == "lingunet" {
            println!(
                "{:.1} maps/s",
                aviary_learners::bench::lingunet_train(&flex, seconds)
            );
        } else {
            let (rate, _) = aviary_learners::bench::stage1_train(&flex, seconds);
            println!("{rate:.1} frames/s");
        }
        return;
    }
    let device = Device::flex().autodiff();
    let mut optim = AdamConfig::new().init();
    let mut timings = Timings::default();
    if which.starts_with("resnet8") {
        let cfg = if which == "resnet8-128x96" {
            ResNet8Config::renderer_size()
        } else {
            ResNet8Config::default()
        };
        let mut model = cfg.init(&device);
        let (h, w) = (cfg.height, cfg.width);
        let x = Tensor::<4>::from_data(
            TensorData::new(noise(32 * 4 * h * w), [32, 4, h, w]),
            &device,
        );
        let y =
            Tensor::<2, Int>::from_data(TensorData::new(vec![3i64; 32 * 18], [32, 18]), &device);
        for i in 0..steps {
            let t0 = Instant::now();
            let loss = binned_cross_entropy(model.forward(x.clone()), y.clone());
            let fwd = t0.elapsed().as_secs_f64();
            let grads = loss.backward();
            let bwd = t0.elapsed().as_secs_f64();
            let grads = GradientsParams::from_grads(grads, &model);
            model = optim.step(1e-3, model, grads);
            timings.record(i, t0, fwd, bwd);
        }
    } else {
        let mut model = UNetConfig::default().init(&device);
        let x = Tensor::<4>::from_data(
            TensorData::new(noise(16 * 3 * 64 * 64), [16, 3, 64, 64]),
            &device,
        );
        let y = Tensor::<4>::from_data(
            TensorData::new(vec![1.0f32; 16 * 64 * 64], [16, 1, 64, 64]),
            &device,
        );
        for i in 0..steps {
            let t0 = Instant::now();
            let loss = bce_with_logits(model.forward(x.clone()), y.clone());
            let fwd = t0.elapsed().as_secs_f64();
            let grads = loss.backward();
            let bwd = t0.elapsed().as_secs_f64();
            let grads = GradientsParams::from_grads(grads, &model);
            model = optim.step(1e-3, model, grads);
            timings.record(i, t0, fwd, bwd);
        }
    }
    timings.summary();
}
