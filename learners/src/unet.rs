//! The fruit segmenter: a 3-level U-Net from RGB to mask logits.
//!
//! ```text
//! enc1: 2 x (3x3 conv, ReLU) 3 -> 16      ------------------------ skip ----+
//! enc2: max-pool 2, 2 x (3x3 conv, ReLU) 16 -> 32   ------- skip ----+        |
//! mid : max-pool 2, 2 x (3x3 conv, ReLU) 32 -> 64                   |        |
//! dec2: 2x2 transposed conv 64 -> 32, concat, 2 x (3x3 conv, ReLU) --+        |
//! dec1: 2x2 transposed conv 32 -> 16, concat, 2 x (3x3 conv, ReLU) ----------+
//! out : 1x1 conv 16 -> 1 (logits)
//! ```
//! 117,041 trainable parameters with the default widths.

use burn::module::Module;
use burn::nn::PaddingConfig2d;
use burn::nn::conv::{Conv2d, Conv2dConfig, ConvTranspose2d, ConvTranspose2dConfig};
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};

use aviary_proto::FieldError;

use crate::layers::{conv_transpose2d, conv2d, conv2d_relu, max_pool2d};

/// Architecture parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
#[schema(default)]
pub struct UNetConfig {
    /// Input channels (RGB = 3).
    pub input_channels: usize,
    /// Channels of the three levels.
    #[schema(value_type = Vec<usize>, min_items = 3, max_items = 3)]
    pub channels: [usize; 3],
    /// Input height, pixels (a multiple of 4).
    pub height: usize,
    /// Input width, pixels (a multiple of 4).
    pub width: usize,
}

impl Default for UNetConfig {
    fn default() -> Self {
        Self {
            input_channels: 3,
            channels: [16, 32, 64],
            height: 64,
            width: 64,
        }
    }
}

fn conv3(cin: usize, cout: usize, device: &Device) -> Conv2d {
    Conv2dConfig::new([cin, cout], [3, 3])
        .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
        .init(device)
}

/// Two 3x3 convolutions with ReLU.
#[derive(Module, Debug)]
pub struct DoubleConv {
    a: Conv2d,
    b: Conv2d,
}

impl DoubleConv {
    fn new(cin: usize, cout: usize, device: &Device) -> Self {
        Self {
            a: conv3(cin, cout, device),
            b: conv3(cout, cout, device),
        }
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        conv2d_relu(&self.b, conv2d_relu(&self.a, x))
    }
}

impl UNetConfig {
    /// Checks the configuration, naming the first bad field.
    pub fn validate(&self) -> Result<(), FieldError> {
        if self.height == 0 || !self.height.is_multiple_of(4) {
            return Err(FieldError::new(
                "model.height",
                "must be a positive multiple of 4",
            ));
        }
        if self.width == 0 || !self.width.is_multiple_of(4) {
            return Err(FieldError::new(
                "model.width",
                "must be a positive multiple of 4",
            ));
        }
        if self.input_channels == 0 || self.channels.contains(&0) {
            return Err(FieldError::new("model.channels", "must be positive"));
        }
        Ok(())
    }

    /// Builds the network with freshly initialised weights on `device`.
    pub fn init(&self, device: &Device) -> UNet {
        let [c1, c2, c3] = self.channels;
        let up = |cin: usize, cout: usize| {
            ConvTranspose2dConfig::new([cin, cout], [2, 2])
                .with_stride([2, 2])
                .init(device)
        };
        UNet {
            enc1: DoubleConv::new(self.input_channels, c1, device),
            enc2: DoubleConv::new(c1, c2, device),
            mid: DoubleConv::new(c2, c3, device),
            up2: up(c3, c2),
            dec2: DoubleConv::new(2 * c2, c2, device),
            up1: up(c2, c1),
            dec1: DoubleConv::new(2 * c1, c1, device),
            out: Conv2dConfig::new([c1, 1], [1, 1]).init(device),
            pool: MaxPool2dConfig::new([2, 2]).init(),
        }
    }
}

/// The U-Net segmenter.
#[derive(Module, Debug)]
pub struct UNet {
    enc1: DoubleConv,
    enc2: DoubleConv,
    mid: DoubleConv,
    up2: ConvTranspose2d,
    dec2: DoubleConv,
    up1: ConvTranspose2d,
    dec1: DoubleConv,
    out: Conv2d,
    pool: MaxPool2d,
}

impl UNet {
    /// `[B, 3, H, W]` images to `[B, 1, H, W]` mask logits.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let e1 = self.enc1.forward(x);
        let e2 = self.enc2.forward(max_pool2d(&self.pool, e1.clone()));
        let m = self.mid.forward(max_pool2d(&self.pool, e2.clone()));
        let d2 = self
            .dec2
            .forward(Tensor::cat(vec![conv_transpose2d(&self.up2, m), e2], 1));
        let d1 = self
            .dec1
            .forward(Tensor::cat(vec![conv_transpose2d(&self.up1, d2), e1], 1));
        conv2d(&self.out, d1)
    }
}
