//! Training the fruit segmenter (U-Net, RGB -> mask logits) on rendered frames with exact
//! masks, and its held-out intersection-over-union.

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::Device;
use rand::RngExt;

use crate::LearnError;
use crate::losses::{bce_with_logits, dice_loss};
use crate::unet::UNet;

use super::config::SegmenterConfig;
use super::sample::{ImageSize, Sample, mirrored};
use super::tensors::{mask_batch, rgb_batch, to_vec};

/// Trains a U-Net from scratch; `progress(step, loss)` is called every 50 steps. Returns the
/// trained network (on the autodiff device) and its last loss.
pub fn train_segmenter(
    cfg: &SegmenterConfig,
    samples: &[Sample],
    size: ImageSize,
    seed: u64,
    device: &Device,
    progress: &mut dyn FnMut(usize, f32),
) -> Result<(UNet, f32), LearnError> {
    if samples.is_empty() {
        return Err(LearnError::Sim(
            "no samples to train the segmenter on".into(),
        ));
    }
    let ad = device.clone().autodiff();
    let mut model = crate::seeded_init::seeded(&ad, seed, |d| cfg.model.init(d));
    let mut optim = AdamConfig::new().init();
    let mut last = f32::NAN;
    for step in 0..cfg.steps {
        let mut rng = aviary_sim::rng::stream(seed.wrapping_add(step as u64), 101);
        let batch: Vec<Sample> = (0..cfg.batch)
            .map(|_| {
                let s = &samples[rng.random_range(0..samples.len())];
                if rng.random_bool(0.5) {
                    mirrored(s, size)
                } else {
                    s.clone()
                }
            })
            .collect();
        let rgbs: Vec<&[u8]> = batch.iter().map(|s| s.rgb.as_slice()).collect();
        let masks: Vec<&[u8]> = batch.iter().map(|s| s.mask.as_slice()).collect();
        let x = rgb_batch(&rgbs, size, &ad);
        let y = mask_batch(&masks, size, &ad);
        let logits = model.forward(x);
        let loss = bce_with_logits(logits.clone(), y.clone())
            + dice_loss(logits, y).mul_scalar(cfg.dice_weight);
        if step % 50 == 0 || step + 1 == cfg.steps {
            last = to_vec(loss.clone())?.first().copied().unwrap_or(f32::NAN);
            progress(step, last);
        }
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = optim.step(cfg.learning_rate, model, grads);
    }
    Ok((model, last))
}

/// Pixel masks predicted for `samples` (logit > 0), in batches.
pub fn predict_masks(
    model: &UNet,
    samples: &[Sample],
    size: ImageSize,
    device: &Device,
) -> Result<Vec<Vec<u8>>, LearnError> {
    let mut out = Vec::with_capacity(samples.len());
    for chunk in samples.chunks(64) {
        let rgbs: Vec<&[u8]> = chunk.iter().map(|s| s.rgb.as_slice()).collect();
        let logits = to_vec(model.forward(rgb_batch(&rgbs, size, device)))?;
        out.extend(
            logits
                .chunks(size.pixels())
                .map(|c| c.iter().map(|&l| u8::from(l > 0.0)).collect()),
        );
    }
    Ok(out)
}

/// Intersection over union of predicted and true fruit pixels, pooled over all `samples`
/// (frames without fruit count through their false positives). `None` without any fruit
/// pixel in either.
pub fn iou(
    model: &UNet,
    samples: &[Sample],
    size: ImageSize,
    device: &Device,
) -> Result<Option<f64>, LearnError> {
    let model = model.valid();
    let pred = predict_masks(&model, samples, size, device)?;
    let (mut inter, mut union) = (0u64, 0u64);
    for (s, p) in samples.iter().zip(&pred) {
        for (&t, &q) in s.mask.iter().zip(p) {
            inter += u64::from(t != 0 && q != 0);
            union += u64::from(t != 0 || q != 0);
        }
    }
    Ok((union > 0).then(|| inter as f64 / union as f64))
}
