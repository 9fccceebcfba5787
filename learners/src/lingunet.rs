//! LingUNet (Blukis et al.; REFERENCE.md A and A2, drif's 2019 configuration): a U-Net over a
//! map whose skip connections are filtered by 1x1 kernels computed from the instruction, so
//! the same map gives different outputs for different instructions.
//!
//! ```text
//! map [c_in, n, n] --enc1--> 48 @ n/2 --enc2--> ... --encL--> 48 @ n/2^L
//!   (each encoder level: 3x3 conv stride 2, instance norm, LeakyReLU)
//! text [50] -> L2-normalised -> per level a linear layer -> a [24, 48] 1x1 kernel
//! level k's skip = its kernel applied to enc_k (24 channels)
//! decoder, deepest first: cat(skip_k, dec_{k+1}) -> 3x3 conv -> LeakyReLU -> nearest x2 ->
//!   3x3 conv (-> LeakyReLU, except the last) ... -> 2 channels @ n
//! outside scores (`outside_from`): cat(skip_1, dec_2) (the top decoder's input, drif's
//!   `convoob(x19)`) or enc3 -> 3x3 conv stride 2 -> LeakyReLU -> 3x3 conv stride 2 -> mean -> 2
//! ```
//! The outputs are the trajectory- and goal-visitation logits over the `n x n` cells plus one
//! "outside the observed region" logit each.

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{InstanceNorm, InstanceNormConfig, Linear, LinearConfig, PaddingConfig2d};
use burn::tensor::module::interpolate;
use burn::tensor::ops::{InterpolateMode, InterpolateOptions};
use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};

use aviary_proto::FieldError;

use crate::layers::{conv2d, conv2d_leaky_relu, instance_norm};
use crate::ops::leaky_relu;

/// Slope of the LeakyReLUs.
const SLOPE: f32 = 0.01;

/// Sizes of a LingUNet.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
#[schema(default)]
pub struct LingUNetConfig {
    /// Input channels of the map (drif: 32 features + 3 others).
    #[schema(minimum = 1, maximum = 1027)]
    pub input_channels: usize,
    /// Side of the square input map, cells (a multiple of 2^levels; drif: 64).
    #[schema(minimum = 8, maximum = 512)]
    pub size: usize,
    /// Encoder and decoder levels (drif: 5).
    #[schema(minimum = 3, maximum = 8)]
    pub levels: usize,
    /// Channels of every encoder level (drif: 48).
    #[schema(minimum = 1, maximum = 1024)]
    pub channels: usize,
    /// Sentence embedding size (drif: 50).
    #[schema(minimum = 1, maximum = 4096)]
    pub text: usize,
    /// Output channels of each level's instruction-conditioned 1x1 kernel (drif: 24).
    #[schema(minimum = 1, maximum = 1024)]
    pub text_kernels: usize,
    /// Where the two "outside" scores are computed from (drif: `decoder`).
    pub outside_from: OutsideFrom,
}

/// The features LingUNet's "outside" scores read.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "kebab-case")]
pub enum OutsideFrom {
    /// The language-filtered top skip and the decoder's features beside it (drif's
    /// `convoob(x19)`): P(outside) can follow the instruction.
    #[default]
    Decoder,
    /// The third encoder level, before any language filter (aviary before issue 34).
    Encoder,
}

impl Default for LingUNetConfig {
    fn default() -> Self {
        Self {
            input_channels: 35,
            size: 64,
            levels: 5,
            channels: 48,
            text: 50,
            text_kernels: 24,
            outside_from: OutsideFrom::Decoder,
        }
    }
}

fn conv(cin: usize, cout: usize, stride: usize, device: &Device) -> Conv2d {
    Conv2dConfig::new([cin, cout], [3, 3])
        .with_stride([stride, stride])
        .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
        .init(device)
}

impl LingUNetConfig {
    /// Checks the sizes, naming the first bad field.
    pub fn validate(&self) -> Result<(), FieldError> {
        if !(3..=8).contains(&self.levels) {
            return Err(FieldError::new("levels", "must be between 3 and 8"));
        }
        if self.size == 0 || !self.size.is_multiple_of(1 << self.levels) {
            return Err(FieldError::new(
                "size",
                format!(
                    "must be a positive multiple of 2^levels = {}",
                    1 << self.levels
                ),
            ));
        }
        if self.size > 512 {
            return Err(FieldError::new("size", "must be at most 512"));
        }
        for (f, v, max) in [
            ("input_channels", self.input_channels, 1027),
            ("channels", self.channels, 1024),
            ("text", self.text, 4096),
            ("text_kernels", self.text_kernels, 1024),
        ] {
            if v == 0 || v > max {
                return Err(FieldError::new(f, format!("must be between 1 and {max}")));
            }
        }
        Ok(())
    }

    /// The network with fresh weights on `device`.
    pub fn init(&self, device: &Device) -> LingUNet {
        let (c, k) = (self.channels, self.text_kernels);
        let levels = self.levels.max(1);
        let encoders = (0..levels)
            .map(|l| conv(if l == 0 { self.input_channels } else { c }, c, 2, device))
            .collect();
        let norms = (0..levels)
            .map(|_| InstanceNormConfig::new(c).init(device))
            .collect();
        let kernels = (0..levels)
            .map(|_| LinearConfig::new(self.text, k * c).init(device))
            .collect();
        // decoders[l] reads level l's skip (and the deeper decoder's output, but for the
        // deepest) and writes at level l - 1's size.
        let decoders = (0..levels)
            .map(|l| {
                let cin = if l + 1 == levels { k } else { k + c };
                let cout = if l == 0 { 2 } else { c };
                DecoderBlock {
                    a: conv(cin, c, 1, device),
                    b: conv(c, cout, 1, device),
                }
            })
            .collect();
        let outside_in = match self.outside_from {
            OutsideFrom::Decoder if levels > 1 => k + c,
            OutsideFrom::Decoder => k,
            OutsideFrom::Encoder => c,
        };
        LingUNet {
            encoders,
            norms,
            kernels,
            decoders,
            outside_a: conv(outside_in, c, 2, device),
            outside_b: conv(c, 2, 2, device),
            channels: c,
            text_kernels: k,
            from_decoder: self.outside_from == OutsideFrom::Decoder,
        }
    }
}

/// One decoder level: 3x3 conv, LeakyReLU, nearest x2 upsampling, 3x3 conv.
#[derive(Module, Debug)]
pub struct DecoderBlock {
    a: Conv2d,
    b: Conv2d,
}

/// The network.
#[derive(Module, Debug)]
pub struct LingUNet {
    encoders: Vec<Conv2d>,
    norms: Vec<InstanceNorm>,
    kernels: Vec<Linear>,
    decoders: Vec<DecoderBlock>,
    outside_a: Conv2d,
    outside_b: Conv2d,
    channels: usize,
    text_kernels: usize,
    from_decoder: bool,
}

/// LingUNet's outputs: logits over `n * n` cells followed by the outside logit.
#[derive(Debug, Clone)]
pub struct VisitationLogits {
    /// Trajectory visitation, `[b, n * n + 1]`.
    pub trajectory: Tensor<2>,
    /// Goal visitation, `[b, n * n + 1]`.
    pub goal: Tensor<2>,
}

impl LingUNet {
    /// Applies each sample's 1x1 kernel `[b, k, c]` to `x` `[b, c, h, w]`: `[b, k, h, w]`.
    fn filter(x: Tensor<4>, kernel: Tensor<3>) -> Tensor<4> {
        let [b, c, h, w] = x.dims();
        let k = kernel.dims()[1];
        kernel
            .matmul(x.reshape([b, c, h * w]))
            .reshape([b, k, h, w])
    }

    /// The visitation logits of `map` `[b, c_in, n, n]` under sentence embeddings `text`
    /// `[b, text]`.
    pub fn forward(&self, map: Tensor<4>, text: Tensor<2>) -> VisitationLogits {
        let [b, _, n, _] = map.dims();
        // L2-normalised sentence embedding (REFERENCE.md A).
        let norm = text
            .clone()
            .powi_scalar(2)
            .sum_dim(1)
            .sqrt()
            .clamp_min(1e-6);
        let text = text.div(norm);
        let mut x = map;
        let mut skips = Vec::with_capacity(self.encoders.len());
        // What the outside scores read (see `OutsideFrom`).
        let mut outside_input = None;
        for (l, (enc, norm)) in self.encoders.iter().zip(&self.norms).enumerate() {
            x = leaky_relu(instance_norm(norm, conv2d(enc, x)), SLOPE);
            if l == 2 && !self.from_decoder {
                outside_input = Some(x.clone());
            }
            let kernel = self.kernels[l].forward(text.clone()).reshape([
                b,
                self.text_kernels,
                self.channels,
            ]);
            skips.push(Self::filter(x.clone(), kernel));
        }
        let levels = self.decoders.len();
        let mut up: Option<Tensor<4>> = None;
        for l in (0..levels).rev() {
            let skip = skips[l].clone();
            let input = match up.take() {
                Some(u) => Tensor::cat(vec![skip, u], 1),
                None => skip,
            };
            if l == 0 && self.from_decoder {
                outside_input = Some(input.clone());
            }
            let [_, _, h, w] = input.dims();
            let dec = &self.decoders[l];
            let y = conv2d_leaky_relu(&dec.a, input, SLOPE);
            let y = interpolate(
                y,
                InterpolateOptions::new(InterpolateMode::Nearest).with_output_size([2 * h, 2 * w]),
            );
            up = Some(if l == 0 {
                conv2d(&dec.b, y)
            } else {
                conv2d_leaky_relu(&dec.b, y, SLOPE)
            });
        }
        let cells = up.unwrap_or_else(|| Tensor::zeros([b, 2, n, n], &text.device()));
        let outside = match outside_input {
            Some(e) => {
                let y = conv2d_leaky_relu(&self.outside_a, e, SLOPE);
                conv2d(&self.outside_b, y)
                    .mean_dim(3)
                    .mean_dim(2)
                    .reshape([b, 2])
            }
            None => Tensor::zeros([b, 2], &text.device()),
        };
        let [_, _, h, w] = cells.dims();
        let cells = cells.reshape([b, 2, h * w]);
        let pick = |i: usize| {
            Tensor::cat(
                vec![
                    cells.clone().narrow(1, i, 1).reshape([b, h * w]),
                    outside.clone().narrow(1, i, 1),
                ],
                1,
            )
        };
        VisitationLogits {
            trajectory: pick(0),
            goal: pick(1),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shapes_follow_the_config_and_the_text_changes_the_output() {
        let device = Device::flex();
        let cfg = LingUNetConfig {
            input_channels: 4,
            size: 32,
            levels: 5,
            channels: 8,
            text: 6,
            text_kernels: 4,
            outside_from: OutsideFrom::Decoder,
        };
        cfg.validate().unwrap_or_else(|e| panic!("{e:?}"));
        let net = crate::seeded_init::seeded(&device, 1, |d| cfg.init(d));
        let default = burn::tensor::Distribution::Default;
        let map: Tensor<4> = crate::seeded_init::random(&device, 2, [2, 4, 32, 32], default);
        let text: Tensor<2> = crate::seeded_init::random(&device, 3, [2, 6], default);
        let out = net.forward(map.clone(), text);
        assert_eq!(out.trajectory.dims(), [2, 32 * 32 + 1]);
        assert_eq!(out.goal.dims(), [2, 32 * 32 + 1]);
        // The same map under two instructions.
        let same = Tensor::cat(vec![map.clone().narrow(0, 0, 1), map.narrow(0, 0, 1)], 0);
        let t = Tensor::<2>::from_data(
            burn::tensor::TensorData::new(
                vec![1.0f32, 0., 0., 0., 0., 0., 0., 0., 0., 0., 0., 1.],
                [2, 6],
            ),
            &device,
        );
        let o = net.forward(same, t).goal;
        let diff: f32 = (o.clone().narrow(0, 0, 1) - o.narrow(0, 1, 1))
            .abs()
            .max()
            .into_scalar();
        assert!(
            diff > 1e-6,
            "the instruction does not reach the output ({diff})"
        );
        assert_eq!(
            LingUNetConfig { size: 20, ..cfg }
                .validate()
                .map_err(|e| e.field),
            Err("size".to_string())
        );
    }
}
