//! The crop embedding of few-shot grounding: a small convolutional network from a 32x32 RGB
//! crop (a region proposal, or a database image) to a 32-number embedding, trained with the
//! triplet loss ([`super::triplet`]) so that crops of one object lie close together
//! whatever the viewpoint, lighting and background. `P(o | box)` is then a kernel density
//! over the database's crops in this space, so an object added to the database is
//! recognised without retraining.
//!
//! ```text
//! 3x3 conv 3 -> 16, ReLU, max-pool 2     32 -> 16
//! 3x3 conv 16 -> 32, ReLU, max-pool 2    16 -> 8
//! 3x3 conv 32 -> 32, ReLU, max-pool 2     8 -> 4
//! linear 512 -> 32
//! ```

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::nn::{Linear, LinearConfig, PaddingConfig2d};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use rand::RngExt;
use rand::seq::SliceRandom;

use aviary_proto::FieldError;
use aviary_sim::object_database::CROP_SIZE;
use aviary_sim::rng::stream;

use super::triplet::triplet_loss;
use crate::LearnError;
use crate::layers::{conv2d_relu, max_pool2d};
use crate::tensors::to_vec;

/// Embedding length.
pub const EMBEDDING: usize = 32;

const SIDE: usize = CROP_SIZE as usize;

/// The network.
#[derive(Module, Debug)]
pub struct CropEmbedding {
    conv1: Conv2d,
    conv2: Conv2d,
    conv3: Conv2d,
    pool: MaxPool2d,
    head: Linear,
}

fn conv3(cin: usize, cout: usize, device: &Device) -> Conv2d {
    Conv2dConfig::new([cin, cout], [3, 3])
        .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
        .init(device)
}

/// `[n, 3, 32, 32]` in [0, 1] from crops of [`CROP_SIZE`] (others are resized).
pub fn crop_batch(crops: &[&image::RgbImage], device: &Device) -> Tensor<4> {
    let px = SIDE * SIDE;
    let mut data = vec![0f32; crops.len() * 3 * px];
    for (i, c) in crops.iter().enumerate() {
        let resized;
        let img = if c.dimensions() == (CROP_SIZE, CROP_SIZE) {
            *c
        } else {
            resized = aviary_sim::object_database::crops::resize_to_crop(c);
            &resized
        };
        for (p, rgb) in img.pixels().enumerate() {
            for ch in 0..3 {
                data[(i * 3 + ch) * px + p] = f32::from(rgb.0[ch]) / 255.0;
            }
        }
    }
    Tensor::from_data(TensorData::new(data, [crops.len(), 3, SIDE, SIDE]), device)
}

impl CropEmbedding {
    /// The `architecture` name of its checkpoints (a network of fixed sizes).
    pub const ARCHITECTURE: &str = "crop-embedding";

    /// Fresh weights on `device` (seed them with [`crate::seeded_init::seeded`]).
    pub fn new(device: &Device) -> Self {
        Self {
            conv1: conv3(3, 16, device),
            conv2: conv3(16, 32, device),
            conv3: conv3(32, 32, device),
            pool: MaxPool2dConfig::new([2, 2]).with_strides([2, 2]).init(),
            head: LinearConfig::new(32 * 4 * 4, EMBEDDING).init(device),
        }
    }

    /// Embeddings `[n, EMBEDDING]` of crops `[n, 3, 32, 32]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<2> {
        let x = max_pool2d(&self.pool, conv2d_relu(&self.conv1, x));
        let x = max_pool2d(&self.pool, conv2d_relu(&self.conv2, x));
        let x = max_pool2d(&self.pool, conv2d_relu(&self.conv3, x));
        let [n, ..] = x.dims();
        self.head.forward(x.reshape([n, 32 * 4 * 4]))
    }

    /// Each crop's embedding, in batches of 256.
    pub fn embed(
        &self,
        crops: &[&image::RgbImage],
        device: &Device,
    ) -> Result<Vec<Vec<f32>>, LearnError> {
        let mut out = Vec::with_capacity(crops.len());
        for chunk in crops.chunks(256) {
            let flat = to_vec(self.forward(crop_batch(chunk, device)))?;
            out.extend(flat.chunks(EMBEDDING).map(<[f32]>::to_vec));
        }
        Ok(out)
    }
}

/// Settings of [`train`].
#[derive(Debug, Clone, PartialEq)]
pub struct CropTraining {
    /// Optimiser steps.
    pub steps: usize,
    /// Objects drawn per batch.
    pub objects_per_batch: usize,
    /// Crops drawn per object (at most its count).
    pub crops_per_object: usize,
    /// Adam's learning rate.
    pub learning_rate: f64,
    /// Seed of the initial weights, the batches and the augmentation.
    pub seed: u64,
}

impl Default for CropTraining {
    fn default() -> Self {
        Self {
            steps: 400,
            objects_per_batch: 16,
            crops_per_object: 4,
            learning_rate: 2e-3,
            seed: 1,
        }
    }
}

/// A crop mirrored left-right with probability one half and its brightness and contrast
/// jittered, as a photo of the object from another day would differ.
fn augment(img: &image::RgbImage, rng: &mut impl RngExt) -> image::RgbImage {
    let mut out = if rng.random_bool(0.5) {
        image::imageops::flip_horizontal(img)
    } else {
        img.clone()
    };
    let gain: f32 = rng.random_range(0.8..1.2);
    let offset: f32 = rng.random_range(-20.0..20.0);
    for p in out.pixels_mut() {
        for c in &mut p.0 {
            *c = (f32::from(*c) * gain + offset).round().clamp(0.0, 255.0) as u8;
        }
    }
    out
}

/// Trains the embedding on `objects` (each the crops of one object; at least two objects
/// with two crops) on `device` (an autodiff device). Returns the network and each step's
/// loss.
pub fn train(
    objects: &[Vec<image::RgbImage>],
    cfg: &CropTraining,
    device: &Device,
) -> Result<(CropEmbedding, Vec<f32>), LearnError> {
    let usable: Vec<&Vec<image::RgbImage>> = objects.iter().filter(|c| c.len() >= 2).collect();
    if usable.len() < 2 {
        return Err(FieldError::new("objects", "need two objects with two crops or more").into());
    }
    if cfg.objects_per_batch < 2 || cfg.crops_per_object < 2 {
        return Err(FieldError::new(
            "objects_per_batch",
            "need at least 2 objects and 2 crops per object in a batch",
        )
        .into());
    }
    let mut net = crate::seeded_init::seeded(device, cfg.seed, CropEmbedding::new);
    let mut optim: ModuleOptimizer = AdamConfig::new().init();
    let mut rng = stream(cfg.seed, 0x3c6e);
    let mut losses = Vec::with_capacity(cfg.steps);
    let mut order: Vec<usize> = (0..usable.len()).collect();
    for _ in 0..cfg.steps {
        order.shuffle(&mut rng);
        let mut crops: Vec<image::RgbImage> = Vec::new();
        let mut labels: Vec<usize> = Vec::new();
        for &o in order.iter().take(cfg.objects_per_batch) {
            let list = usable[o];
            let mut idx: Vec<usize> = (0..list.len()).collect();
            idx.shuffle(&mut rng);
            for &k in idx.iter().take(cfg.crops_per_object) {
                crops.push(augment(&list[k], &mut rng));
                labels.push(o);
            }
        }
        let refs: Vec<&image::RgbImage> = crops.iter().collect();
        let Some(loss) = triplet_loss(net.forward(crop_batch(&refs, device)), &labels) else {
            continue;
        };
        losses.push(loss.clone().into_scalar::<f32>());
        let grads = GradientsParams::from_grads(loss.backward(), &net);
        net = optim.step(cfg.learning_rate, net, grads);
    }
    Ok((net, losses))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Plain-coloured crops of four "objects" (red, green, blue, yellow squares on grey, at
    /// random positions and sizes): the trained embedding puts new crops of each nearer its
    /// own object's exemplars than any other's.
    #[test]
    fn learns_to_tell_coloured_squares_apart() -> Result<(), LearnError> {
        let colours = [
            [200u8, 30, 30],
            [30, 180, 40],
            [40, 60, 210],
            [220, 200, 30],
        ];
        let mut rng = stream(7, 1);
        let mut make = |c: [u8; 3]| {
            let s = rng.random_range(10u32..24);
            let (x0, y0) = (rng.random_range(0..32 - s), rng.random_range(0..32 - s));
            image::RgbImage::from_fn(32, 32, |x, y| {
                if (x0..x0 + s).contains(&x) && (y0..y0 + s).contains(&y) {
                    image::Rgb(c)
                } else {
                    image::Rgb([120, 120, 120])
                }
            })
        };
        let objects: Vec<Vec<image::RgbImage>> = colours
            .iter()
            .map(|&c| (0..8).map(|_| make(c)).collect())
            .collect();
        let queries: Vec<Vec<image::RgbImage>> = colours
            .iter()
            .map(|&c| (0..4).map(|_| make(c)).collect())
            .collect();
        let device = Device::flex().autodiff();
        let cfg = CropTraining {
            steps: 60,
            objects_per_batch: 4,
            ..CropTraining::default()
        };
        let (net, losses) = train(&objects, &cfg, &device)?;
        assert!(losses.len() == 60 && losses.iter().all(|l| l.is_finite()));
        // The same seed trains the same network, bit for bit.
        let (_, again) = train(&objects, &cfg, &device)?;
        assert_eq!(
            losses.iter().map(|l| l.to_bits()).collect::<Vec<_>>(),
            again.iter().map(|l| l.to_bits()).collect::<Vec<_>>()
        );
        let exemplars: Vec<Vec<Vec<f32>>> = objects
            .iter()
            .map(|o| net.embed(&o.iter().collect::<Vec<_>>(), &device))
            .collect::<Result<_, _>>()?;
        let kde = super::super::alignment::KernelDensity::new(
            super::super::alignment::IMAGE_VARIANCE,
            exemplars,
        )?;
        for (o, qs) in queries.iter().enumerate() {
            for e in net.embed(&qs.iter().collect::<Vec<_>>(), &device)? {
                let p = kde.posterior(&e);
                let best = (0..p.len()).max_by(|&a, &b| p[a].total_cmp(&p[b]));
                assert_eq!(best, Some(o), "{p:?}");
            }
        }
        Ok(())
    }

    #[test]
    fn batches_are_channel_planes_in_unit_range() {
        let img = image::RgbImage::from_fn(32, 32, |x, _| image::Rgb([255, x as u8, 0]));
        let t = crop_batch(&[&img], &Device::flex());
        assert_eq!(t.dims(), [1, 3, 32, 32]);
        let v = to_vec(t).expect("values");
        assert_eq!(v[0], 1.0);
        assert!((v[1024 + 5] - 5.0 / 255.0).abs() < 1e-6);
        assert_eq!(v[2048 + 7], 0.0);
    }
}
