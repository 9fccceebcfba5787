//! Forward passes of burn's convolution modules through aviary's [`ops`](crate::ops): the
//! modules (and so their parameters and checkpoint names) stay burn's own.

use burn::nn::conv::{Conv2d, ConvTranspose2d};
use burn::nn::pool::MaxPool2d;
use burn::nn::{BatchNorm, InstanceNorm, PaddingConfig2d};
use burn::tensor::Tensor;

use crate::ops;

fn symmetric_padding(p: &PaddingConfig2d, kernel: [usize; 2]) -> [usize; 2] {
    match *p {
        PaddingConfig2d::Valid => [0, 0],
        // aviary's layers only use symmetric explicit padding (or "same" with odd kernels).
        PaddingConfig2d::Explicit(top, left, _, _) => [top, left],
        PaddingConfig2d::Same => [(kernel[0] - 1) / 2, (kernel[1] - 1) / 2],
    }
}

/// A convolution module's weight, bias (zeros where it has none) and hyper-parameters.
fn conv_parts(conv: &Conv2d) -> (Tensor<4>, Tensor<1>, ops::ConvParams) {
    let weight = conv.weight.val();
    let [cout, ..] = weight.dims();
    let bias = match &conv.bias {
        Some(b) => b.val(),
        None => Tensor::zeros([cout], &weight.device()),
    };
    let padding = symmetric_padding(&conv.padding, conv.kernel_size);
    (weight, bias, [conv.stride, padding, conv.dilation])
}

/// `conv.forward(x)`, computed by [`ops::conv2d`].
pub fn conv2d(conv: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    let (weight, bias, params) = conv_parts(conv);
    ops::conv2d(x, weight, bias, params)
}

/// `leaky_relu(conv.forward(x), slope)` (slope 0: ReLU), computed by
/// [`ops::conv2d_leaky_relu`] as one operation.
pub fn conv2d_leaky_relu(conv: &Conv2d, x: Tensor<4>, slope: f32) -> Tensor<4> {
    let (weight, bias, params) = conv_parts(conv);
    ops::conv2d_leaky_relu(x, weight, bias, params, slope)
}

/// `relu(conv.forward(x))`: [`conv2d_leaky_relu`] at slope 0.
pub fn conv2d_relu(conv: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    conv2d_leaky_relu(conv, x, 0.0)
}

/// `conv.forward(x)` of a transposed convolution, computed by [`ops::conv_transpose2d`].
pub fn conv_transpose2d(conv: &ConvTranspose2d, x: Tensor<4>) -> Tensor<4> {
    let weight = conv.weight.val();
    let [_, cout, ..] = weight.dims();
    let bias = match &conv.bias {
        Some(b) => b.val(),
        None => Tensor::zeros([cout], &weight.device()),
    };
    ops::conv_transpose2d(
        x,
        weight,
        bias,
        [conv.stride, conv.padding, conv.dilation],
        conv.padding_out,
    )
}

/// `pool.forward(x)`, computed by [`ops::max_pool2d`] (burn's own pooling where aviary's
/// kernel does not apply: dilation or ceil mode).
pub fn max_pool2d(pool: &MaxPool2d, x: Tensor<4>) -> Tensor<4> {
    if pool.dilation != [1, 1] || pool.ceil_mode {
        return pool.forward(x);
    }
    let padding = symmetric_padding(&pool.padding, pool.kernel_size);
    ops::max_pool2d(x, [pool.kernel_size, pool.stride, padding])
}

/// `norm.forward(x)`, computed by [`ops::instance_norm`].
pub fn instance_norm(norm: &InstanceNorm, x: Tensor<4>) -> Tensor<4> {
    let c = norm.num_channels;
    let device = x.device();
    let gamma = match &norm.gamma {
        Some(g) => g.val(),
        None => Tensor::ones([c], &device),
    };
    let beta = match &norm.beta {
        Some(b) => b.val(),
        None => Tensor::zeros([c], &device),
    };
    ops::instance_norm(x, gamma, beta, norm.epsilon as f32)
}

/// `relu(bn.forward(x))`. In training (an autodiff device and the layer not frozen, as burn
/// decides) the normalisation and the ReLU are one [`ops::batch_norm_train`] and the running
/// statistics are updated as burn's module does; in inference burn's module runs, then
/// [`ops::relu`].
pub fn batch_norm_relu(bn: &BatchNorm, x: Tensor<4>) -> Tensor<4> {
    let device = x.device();
    if !(device.is_autodiff() && bn.training.is_enabled()) {
        return ops::relu(bn.forward(x));
    }
    let (y, mean, var) = ops::batch_norm_train(
        x,
        bn.gamma.val(),
        bn.beta.val(),
        bn.epsilon as f32,
        Some(0.0),
    );
    let m = bn.momentum;
    let running_mean = bn.running_mean.value_sync().to_device(&device);
    let running_var = bn.running_var.value_sync().to_device(&device);
    bn.running_mean.update(
        running_mean
            .mul_scalar(1.0 - m)
            .add(mean.detach().mul_scalar(m))
            .detach(),
    );
    bn.running_var.update(
        running_var
            .mul_scalar(1.0 - m)
            .add(var.detach().mul_scalar(m))
            .detach(),
    );
    y
}
