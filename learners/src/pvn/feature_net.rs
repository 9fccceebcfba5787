//! PVN2's per-frame feature net, drif's "ResNet13S" for 128-wide images (REFERENCE.md A2): a
//! 3 -> 32 3x3 conv, then three pairs of (strided residual block, residual block) with strides
//! 2, 2, 1 and 32 channels throughout; each block is twice (instance norm -> 3x3 conv ->
//! LeakyReLU); strided blocks skip through an average pool. A 128 x 96 frame gives 32 x 24 x 32
//! features (a quarter of the resolution). Frames are standardised by their own mean and
//! standard deviation first.

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{InstanceNorm, InstanceNormConfig, PaddingConfig2d};
use burn::tensor::module::avg_pool2d;
use burn::tensor::ops::AvgPoolOptions;
use burn::tensor::{Device, Tensor};

use crate::layers::{conv2d_leaky_relu, instance_norm};

const SLOPE: f32 = 0.01;

fn conv(cin: usize, cout: usize, stride: usize, device: &Device) -> Conv2d {
    Conv2dConfig::new([cin, cout], [3, 3])
        .with_stride([stride, stride])
        .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
        .init(device)
}

/// One residual block: `x + f(x)` with `f` = 2 x (instance norm, 3x3 conv, LeakyReLU); the
/// first conv has the block's stride and the skip is average-pooled to match.
#[derive(Module, Debug)]
pub struct ResidualBlock {
    norm_a: InstanceNorm,
    conv_a: Conv2d,
    norm_b: InstanceNorm,
    conv_b: Conv2d,
    stride: usize,
}

impl ResidualBlock {
    fn new(channels: usize, stride: usize, device: &Device) -> Self {
        Self {
            norm_a: InstanceNormConfig::new(channels).init(device),
            conv_a: conv(channels, channels, stride, device),
            norm_b: InstanceNormConfig::new(channels).init(device),
            conv_b: conv(channels, channels, 1, device),
            stride,
        }
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let y = conv2d_leaky_relu(&self.conv_a, instance_norm(&self.norm_a, x.clone()), SLOPE);
        let y = conv2d_leaky_relu(&self.conv_b, instance_norm(&self.norm_b, y), SLOPE);
        let skip = if self.stride > 1 {
            let s = self.stride;
            let options = AvgPoolOptions {
                kernel_size: [s, s],
                stride: [s, s],
                padding: [(0, 0), (0, 0)],
                count_include_pad: true,
                ceil_mode: false,
            };
            avg_pool2d(x, options)
        } else {
            x
        };
        skip + y
    }
}

/// The feature net.
#[derive(Module, Debug)]
pub struct FeatureNet {
    stem: Conv2d,
    blocks: Vec<ResidualBlock>,
}

impl FeatureNet {
    /// drif's net with `channels` (32) on `device`.
    pub fn new(channels: usize, device: &Device) -> Self {
        let c = channels.max(1);
        let blocks = [2, 1, 2, 1, 1, 1]
            .into_iter()
            .map(|s| ResidualBlock::new(c, s, device))
            .collect();
        Self {
            stem: conv(3, c, 1, device),
            blocks,
        }
    }

    /// Image pixels per feature pixel.
    pub const DOWNSCALE: usize = 4;

    /// Features `[b, channels, h / 4, w / 4]` of RGB frames `[b, 3, h, w]` (any range; each
    /// frame is standardised by its own mean and standard deviation).
    pub fn forward(&self, frames: Tensor<4>) -> Tensor<4> {
        let [b, c, h, w] = frames.dims();
        let flat = frames.reshape([b, c * h * w]);
        let mean = flat.clone().mean_dim(1);
        let centred = flat - mean;
        let std = centred
            .clone()
            .powi_scalar(2)
            .mean_dim(1)
            .sqrt()
            .clamp_min(1e-5);
        let x = centred.div(std).reshape([b, c, h, w]);
        let mut x = conv2d_leaky_relu(&self.stem, x, SLOPE);
        for block in &self.blocks {
            x = block.forward(x);
        }
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Distribution;

    #[test]
    fn a_128x96_frame_gives_32_features_at_a_quarter_of_the_resolution() {
        let device = Device::flex();
        let net = crate::seeded_init::seeded(&device, 1, |d| FeatureNet::new(32, d));
        let frames: Tensor<4> =
            crate::seeded_init::random(&device, 2, [2, 3, 96, 128], Distribution::Default);
        let f = net.forward(frames.clone());
        assert_eq!(f.dims(), [2, 32, 24, 32]);
        // Standardised per frame: a brighter copy of the same frame gives the same features.
        let brighter = frames.clone().mul_scalar(2.0).add_scalar(0.5);
        let d: f32 = (net.forward(brighter) - f).abs().max().into_scalar();
        assert!(d < 1e-3, "{d}");
    }
}
