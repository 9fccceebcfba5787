//! Training a U-Net segmenter (RGB -> mask logits) on rendered frames with exact masks, and
//! its held-out intersection-over-union: the orchard's fruit segmenter and few-shot
//! grounding's objectness network are both trained here.

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::Device;
use rand::RngExt;
use serde::{Deserialize, Serialize};

use crate::LearnError;
use crate::losses::{bce_with_logits, dice_loss};
use crate::tensors::{ImageSize, mask_batch, rgb_batch, to_vec};
use crate::unet::{UNet, UNetConfig};

/// A training frame of a segmenter: row-major RGB8 (`height * width * 3` bytes) and its
/// target mask (`height * width` bytes, nonzero on the segmented pixels).
pub trait MaskedImage {
    /// The frame's RGB8 bytes.
    fn rgb(&self) -> &[u8];
    /// The frame's target mask.
    fn mask(&self) -> &[u8];
}

/// A frame and its mask, owned.
#[derive(Debug, Clone, PartialEq)]
pub struct MaskedFrame {
    /// RGB8, `height * width * 3` bytes.
    pub rgb: Vec<u8>,
    /// Target mask, `height * width` bytes.
    pub mask: Vec<u8>,
}

impl MaskedImage for MaskedFrame {
    fn rgb(&self) -> &[u8] {
        &self.rgb
    }
    fn mask(&self) -> &[u8] {
        &self.mask
    }
}

/// A frame and its mask mirrored left to right (the segmenter's augmentation).
pub fn mirror_pixels(rgb: &[u8], mask: &[u8], size: ImageSize) -> (Vec<u8>, Vec<u8>) {
    let (w, h) = (size.width, size.height);
    let mut out_rgb = vec![0u8; rgb.len()];
    let mut out_mask = vec![0u8; mask.len()];
    for y in 0..h {
        for x in 0..w {
            let (src, dst) = (y * w + x, y * w + (w - 1 - x));
            out_rgb[3 * dst..3 * dst + 3].copy_from_slice(&rgb[3 * src..3 * src + 3]);
            out_mask[dst] = mask[src];
        }
    }
    (out_rgb, out_mask)
}

/// Segmenter training.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
#[schema(default)]
pub struct SegmenterConfig {
    /// The U-Net (its input size must be the rendered frame size).
    pub model: UNetConfig,
    /// Optimizer steps.
    pub steps: usize,
    /// Samples per step.
    #[schema(minimum = 1)]
    pub batch: usize,
    /// Adam learning rate.
    #[schema(exclusive_minimum = 0)]
    pub learning_rate: f64,
    /// Weight of the Dice term added to the BCE loss.
    #[schema(minimum = 0)]
    pub dice_weight: f64,
}

impl Default for SegmenterConfig {
    fn default() -> Self {
        Self {
            model: UNetConfig {
                input_channels: 3,
                channels: [8, 16, 32],
                height: 96,
                width: 128,
            },
            steps: 500,
            batch: 16,
            learning_rate: 2e-3,
            dice_weight: 0.5,
        }
    }
}

/// Trains a U-Net from scratch; `progress(step, loss)` is called every 50 steps. Returns the
/// trained network (on the autodiff device) and its last loss.
pub fn train_segmenter<S: MaskedImage>(
    cfg: &SegmenterConfig,
    samples: &[S],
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
        let batch: Vec<(Vec<u8>, Vec<u8>)> = (0..cfg.batch)
            .map(|_| {
                let s = &samples[rng.random_range(0..samples.len())];
                if rng.random_bool(0.5) {
                    mirror_pixels(s.rgb(), s.mask(), size)
                } else {
                    (s.rgb().to_vec(), s.mask().to_vec())
                }
            })
            .collect();
        let rgbs: Vec<&[u8]> = batch.iter().map(|(rgb, _)| rgb.as_slice()).collect();
        let masks: Vec<&[u8]> = batch.iter().map(|(_, mask)| mask.as_slice()).collect();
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
pub fn predict_masks<S: MaskedImage>(
    model: &UNet,
    samples: &[S],
    size: ImageSize,
    device: &Device,
) -> Result<Vec<Vec<u8>>, LearnError> {
    let mut out = Vec::with_capacity(samples.len());
    for chunk in samples.chunks(64) {
        let rgbs: Vec<&[u8]> = chunk.iter().map(MaskedImage::rgb).collect();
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
pub fn iou<S: MaskedImage>(
    model: &UNet,
    samples: &[S],
    size: ImageSize,
    device: &Device,
) -> Result<Option<f64>, LearnError> {
    let model = model.valid();
    let pred = predict_masks(&model, samples, size, device)?;
    let (mut inter, mut union) = (0u64, 0u64);
    for (s, p) in samples.iter().zip(&pred) {
        for (&t, &q) in s.mask().iter().zip(p) {
            inter += u64::from(t != 0 && q != 0);
            union += u64::from(t != 0 || q != 0);
        }
    }
    Ok((union > 0).then(|| inter as f64 / union as f64))
}
