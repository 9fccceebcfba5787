//! The thesis's waypoint predictor: ResNet8 after Kaufmann et al.'s drone-racing network
//! (DroNet), REFERENCE.md B.
//!
//! ```text
//! [B, 4, H, W] -> conv 5x5/2 (32) -> max-pool 3x3/2
//!   -> res block 48: C(R(B(C(R(B(x)))))) + C1x1(x), stride 2
//!   -> res block 72: same, stride 2
//!   -> ReLU -> flatten (72 * H/16 * W/16) -> FC hidden -> ReLU -> FC 1800 logits
//! ```
//! C = 3x3 convolution, R = ReLU, B = batch norm; the shortcut is a strided 1x1 convolution.
//! At 64x64 it has 879,072 trainable parameters (with a 256-unit hidden layer).

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, Linear, LinearConfig, PaddingConfig2d};
use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};

use aviary_proto::FieldError;

use crate::bins::LOGITS;
use crate::layers::{batch_norm_relu, conv2d, max_pool2d};
use crate::ops::relu;

/// Architecture parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
#[schema(default)]
pub struct ResNet8Config {
    /// Input channels (RGB + mask = 4).
    pub input_channels: usize,
    /// Input height, pixels (a multiple of 16).
    pub height: usize,
    /// Input width, pixels (a multiple of 16).
    pub width: usize,
    /// Channels of the stem and of the two residual blocks.
    #[schema(value_type = Vec<usize>, min_items = 3, max_items = 3)]
    pub channels: [usize; 3],
    /// Units of the hidden fully connected layer.
    pub hidden: usize,
    /// Output logits (3 waypoints x 6 DoF x 100 bins).
    pub logits: usize,
}

impl Default for ResNet8Config {
    fn default() -> Self {
        Self {
            input_channels: 4,
            height: 64,
            width: 64,
            channels: [32, 48, 72],
            hidden: 256,
            logits: LOGITS,
        }
    }
}

impl ResNet8Config {
    /// The configuration at the renderer's image size (128x96).
    pub fn renderer_size() -> Self {
        Self {
            height: 96,
            width: 128,
            ..Self::default()
        }
    }

    /// Checks the configuration, naming the first bad field.
    pub fn validate(&self) -> Result<(), FieldError> {
        if self.height == 0 || !self.height.is_multiple_of(16) {
            return Err(FieldError::new(
                "model.height",
                "must be a positive multiple of 16",
            ));
        }
        if self.width == 0 || !self.width.is_multiple_of(16) {
            return Err(FieldError::new(
                "model.width",
                "must be a positive multiple of 16",
            ));
        }
        if self.input_channels == 0
            || self.channels.contains(&0)
            || self.hidden == 0
            || self.logits == 0
        {
            return Err(FieldError::new(
                "model",
                "channel, hidden and logit counts must be positive",
            ));
        }
        Ok(())
    }

    /// Features entering the first fully connected layer.
    pub fn flat_features(&self) -> usize {
        self.channels[2] * (self.height / 16) * (self.width / 16)
    }

    /// Builds the network with freshly initialised weights on `device`.
    pub fn init(&self, device: &Device) -> ResNet8 {
        let [c0, c1, c2] = self.channels;
        ResNet8 {
            stem: Conv2dConfig::new([self.input_channels, c0], [5, 5])
                .with_stride([2, 2])
                .with_padding(PaddingConfig2d::Explicit(2, 2, 2, 2))
                .init(device),
            pool: MaxPool2dConfig::new([3, 3])
                .with_strides([2, 2])
                .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                .init(),
            block1: ResBlock::new(c0, c1, device),
            block2: ResBlock::new(c1, c2, device),
            fc: LinearConfig::new(self.flat_features(), self.hidden).init(device),
            head: LinearConfig::new(self.hidden, self.logits).init(device),
        }
    }
}

/// A residual block with a strided convolutional shortcut.
#[derive(Module, Debug)]
pub struct ResBlock {
    bn1: BatchNorm,
    conv1: Conv2d,
    bn2: BatchNorm,
    conv2: Conv2d,
    shortcut: Conv2d,
}

impl ResBlock {
    fn new(cin: usize, cout: usize, device: &Device) -> Self {
        Self {
            bn1: BatchNormConfig::new(cin).init(device),
            conv1: Conv2dConfig::new([cin, cout], [3, 3])
                .with_stride([2, 2])
                .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                .init(device),
            bn2: BatchNormConfig::new(cout).init(device),
            conv2: Conv2dConfig::new([cout, cout], [3, 3])
                .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                .init(device),
            shortcut: Conv2dConfig::new([cin, cout], [1, 1])
                .with_stride([2, 2])
                .init(device),
        }
    }

    /// `[B, cin, H, W]` to `[B, cout, H/2, W/2]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let y = conv2d(&self.conv1, batch_norm_relu(&self.bn1, x.clone()));
        let y = conv2d(&self.conv2, batch_norm_relu(&self.bn2, y));
        y + conv2d(&self.shortcut, x)
    }
}

/// The ResNet8 waypoint classifier.
#[derive(Module, Debug)]
pub struct ResNet8 {
    stem: Conv2d,
    pool: MaxPool2d,
    block1: ResBlock,
    block2: ResBlock,
    fc: Linear,
    head: Linear,
}

impl ResNet8 {
    /// `[B, C, H, W]` images to `[B, 1800]` logits.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<2> {
        let x = max_pool2d(&self.pool, conv2d(&self.stem, x));
        let x = self.block2.forward(self.block1.forward(x));
        let x = relu(x).flatten::<2>(1, 3);
        self.head.forward(relu(self.fc.forward(x)))
    }
}
