//! aviary's CPU kernels against burn's own operations, on every operation shape the networks
//! use: each network takes a few training steps with [`ops::record_shapes`] listening, then
//! every recorded shape is computed both ways (values and the gradients of every input) and
//! must agree within 1e-4 of the reference's largest magnitude.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use burn::nn::InstanceNormConfig;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::module::{conv_transpose2d, conv2d, max_pool2d};
use burn::tensor::ops::{ConvOptions, ConvTransposeOptions, MaxPoolOptions};
use burn::tensor::{Device, Int, Tensor, TensorData};

use aviary_learners::bench;
use aviary_learners::losses::{bce_with_logits, binned_cross_entropy};
use aviary_learners::ops::{self, OpShape};
use aviary_learners::pvn::control::{ControlInput, ControlNet, bc_loss, bc_targets};
use aviary_learners::resnet8::ResNet8Config;
use aviary_learners::unet::UNetConfig;

/// Relative tolerance of the reference tests.
const RELATIVE: f32 = 1e-4;

fn noise(n: usize, seed: u64) -> Vec<f32> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..n)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 40) as f32) / (1u64 << 23) as f32 - 1.0
        })
        .collect()
}

fn random<const D: usize>(shape: [usize; D], seed: u64, device: &Device) -> Tensor<D> {
    let n = shape.iter().product();
    Tensor::from_data(TensorData::new(noise(n, seed), shape), device)
}

/// `got` equals `want` within [`RELATIVE`] of `want`'s largest magnitude.
fn assert_close<const D: usize>(what: &str, shape: &OpShape, got: Tensor<D>, want: Tensor<D>) {
    assert_eq!(got.dims(), want.dims(), "{what} of {shape:?}: shapes");
    let got = aviary_learners::tensors::to_vec(got).unwrap();
    let want = aviary_learners::tensors::to_vec(want).unwrap();
    let scale = want.iter().fold(0f32, |m, v| m.max(v.abs())).max(1e-20);
    let err = got
        .iter()
        .zip(&want)
        .fold(0f32, |m, (a, b)| m.max((a - b).abs()));
    assert!(
        err <= RELATIVE * scale,
        "{what} of {shape:?}: max error {err} vs largest value {scale}"
    );
}

/// The output of `f(x, w, b)` on random inputs of the given shapes (seeded by `seed`) and
/// the gradients of `sum(f * r)` for a random `r` with respect to `x`, `w` and `b`.
fn value_and_grads(
    x: [usize; 4],
    w: [usize; 4],
    b: usize,
    seed: u64,
    f: impl Fn(Tensor<4>, Tensor<4>, Tensor<1>) -> Tensor<4>,
) -> (Tensor<4>, Tensor<4>, Tensor<4>, Tensor<1>) {
    let device = Device::flex().autodiff();
    let xt = random(x, seed, &device).require_grad();
    let wt = random(w, seed + 1, &device).require_grad();
    let bt = random([b], seed + 2, &device).require_grad();
    let y = f(xt.clone(), wt.clone(), bt.clone());
    let r = random(y.dims(), seed + 3, &device);
    let g = (y.clone() * r).sum().backward();
    (
        y,
        xt.grad(&g).unwrap(),
        wt.grad(&g).unwrap(),
        bt.grad(&g).unwrap(),
    )
}

/// [`value_and_grads`] of aviary's op and of burn's agree.
fn assert_conv_close(
    shape: &OpShape,
    ours: (Tensor<4>, Tensor<4>, Tensor<4>, Tensor<1>),
    theirs: (Tensor<4>, Tensor<4>, Tensor<4>, Tensor<1>),
) {
    assert_close("output", shape, ours.0, theirs.0);
    assert_close("input gradient", shape, ours.1, theirs.1);
    assert_close("weight gradient", shape, ours.2, theirs.2);
    assert_close("bias gradient", shape, ours.3, theirs.3);
}

/// Computes one recorded operation with aviary's op and with burn's, and compares the values
/// and the gradients of `sum(y * r)` for a random `r`.
fn check(shape: &OpShape) {
    match shape {
        OpShape::Conv2d { x, w, params } => {
            let [stride, padding, dilation] = *params;
            let options = ConvOptions::new(stride, padding, dilation, 1);
            let ours = value_and_grads(*x, *w, w[0], 1, |x, w, b| ops::conv2d(x, w, b, *params));
            let theirs = value_and_grads(*x, *w, w[0], 1, |x, w, b| {
                conv2d(x, w, Some(b), options.clone())
            });
            assert_conv_close(shape, ours, theirs);
        }
        OpShape::Conv2dAct {
            x,
            w,
            params,
            slope,
        } => {
            let [stride, padding, dilation] = *params;
            let options = ConvOptions::new(stride, padding, dilation, 1);
            let ours = value_and_grads(*x, *w, w[0], 26, |x, w, b| {
                ops::conv2d_leaky_relu(x, w, b, *params, *slope)
            });
            let theirs = value_and_grads(*x, *w, w[0], 26, |x, w, b| {
                let z = conv2d(x, w, Some(b), options.clone());
                if *slope == 0.0 {
                    burn::tensor::activation::relu(z)
                } else {
                    burn::tensor::activation::leaky_relu(z, f64::from(*slope))
                }
            });
            assert_conv_close(shape, ours, theirs);
        }
        OpShape::ConvTranspose2d {
            x,
            w,
            params,
            padding_out,
        } => {
            let [stride, padding, dilation] = *params;
            let options = ConvTransposeOptions::new(stride, padding, *padding_out, dilation, 1);
            let ours = value_and_grads(*x, *w, w[1], 5, |x, w, b| {
                ops::conv_transpose2d(x, w, b, *params, *padding_out)
            });
            let theirs = value_and_grads(*x, *w, w[1], 5, |x, w, b| {
                conv_transpose2d(x, w, Some(b), options.clone())
            });
            assert_conv_close(shape, ours, theirs);
        }
        OpShape::MaxPool2d { .. } => check_max_pool(shape),
        OpShape::BatchNormTrain { .. } => check_batch_norm(shape),
        OpShape::GatherWeighted { .. } => check_gather_weighted(shape),
        OpShape::InstanceNorm { .. } => check_instance_norm(shape),
        OpShape::LeakyRelu { .. } => check_leaky_relu(shape),
    }
}

/// [`check`] of one `MaxPool2d` shape.
fn check_max_pool(shape: &OpShape) {
    let OpShape::MaxPool2d { x, params } = shape else {
        unreachable!("check_max_pool checks MaxPool2d shapes")
    };
    let device = Device::flex().autodiff();
    let [kernel, stride, padding] = *params;
    let run = |ours: bool| {
        let xt = random(*x, 9, &device).require_grad();
        let y = if ours {
            ops::max_pool2d(xt.clone(), *params)
        } else {
            max_pool2d(
                xt.clone(),
                MaxPoolOptions::new(kernel)
                    .with_stride(stride)
                    .with_padding(padding),
            )
        };
        let r = random(y.dims(), 10, &device);
        let g = (y.clone() * r).sum().backward();
        (y, xt.grad(&g).unwrap())
    };
    let (a, b) = (run(true), run(false));
    assert_close("output", shape, a.0, b.0);
    assert_close("input gradient", shape, a.1, b.1);
}

/// [`check`] of one `BatchNormTrain` shape.
fn check_batch_norm(shape: &OpShape) {
    let OpShape::BatchNormTrain { x, slope } = shape else {
        unreachable!("check_batch_norm checks BatchNormTrain shapes")
    };
    let device = Device::flex().autodiff();
    let c = x[1];
    let run = |ours: bool| {
        let xt = random(*x, 30, &device).require_grad();
        let gamma = random([c], 31, &device).require_grad();
        let beta = random([c], 32, &device).require_grad();
        let (y, mean, var) = if ours {
            ops::batch_norm_train(xt.clone(), gamma.clone(), beta.clone(), 1e-5, *slope)
        } else {
            let r = burn::tensor::module::batch_norm_train(
                xt.clone(),
                gamma.clone(),
                beta.clone(),
                1e-5,
            );
            let y = match slope {
                Some(s) if *s == 0.0 => burn::tensor::activation::relu(r.output),
                Some(s) => burn::tensor::activation::leaky_relu(r.output, f64::from(*s)),
                None => r.output,
            };
            (y, r.mean, r.variance)
        };
        let r = random(y.dims(), 33, &device);
        let g = (y.clone() * r).sum().backward();
        (
            y,
            mean,
            var,
            xt.grad(&g).unwrap(),
            gamma.grad(&g).unwrap(),
            beta.grad(&g).unwrap(),
        )
    };
    let (a, b) = (run(true), run(false));
    assert_close("output", shape, a.0, b.0);
    assert_close("batch mean", shape, a.1, b.1);
    assert_close("batch variance", shape, a.2, b.2);
    assert_close("input gradient", shape, a.3, b.3);
    assert_close("gamma gradient", shape, a.4, b.4);
    assert_close("beta gradient", shape, a.5, b.5);
}

/// [`check`] of one `GatherWeighted` shape.
fn check_gather_weighted(shape: &OpShape) {
    let OpShape::GatherWeighted { source, taps } = shape else {
        unreachable!("check_gather_weighted checks GatherWeighted shapes")
    };
    let device = Device::flex().autodiff();
    let ([c, m], [k, n]) = (*source, *taps);
    // Taps anywhere in the row (repeats included), weights as bilinear ones: in [0, 1].
    let idx: Vec<i64> = (0..k * n).map(|i| ((i * 7919 + 13) % m) as i64).collect();
    let idx = Tensor::<2, Int>::from_data(TensorData::new(idx, [k, n]), &device);
    let w = random([k, n], 17, &device).abs();
    let run = |ours: bool| {
        let st = random([c, m], 18, &device).require_grad();
        let y = if ours {
            ops::gather_weighted(st.clone(), idx.clone(), w.clone())
        } else {
            (0..k)
                .map(|r| {
                    let rows = idx.clone().slice([r..r + 1, 0..n]).reshape([n]);
                    st.clone()
                        .select(1, rows)
                        .mul(w.clone().slice([r..r + 1, 0..n]))
                })
                .reduce(|a, b| a + b)
                .unwrap()
        };
        let r = random(y.dims(), 19, &device);
        let g = (y.clone() * r).sum().backward();
        (y, st.grad(&g).unwrap())
    };
    let (a, b) = (run(true), run(false));
    assert_close("output", shape, a.0, b.0);
    assert_close("source gradient", shape, a.1, b.1);
}

/// [`check`] of one `InstanceNorm` shape.
fn check_instance_norm(shape: &OpShape) {
    let OpShape::InstanceNorm { x } = shape else {
        unreachable!("check_instance_norm checks InstanceNorm shapes")
    };
    let device = Device::flex().autodiff();
    let c = x[1];
    let run = |ours: bool| {
        let xt = random(*x, 13, &device).require_grad();
        let gamma = random([c], 14, &device).require_grad();
        let beta = random([c], 15, &device).require_grad();
        let y = if ours {
            ops::instance_norm(xt.clone(), gamma.clone(), beta.clone(), 1e-5)
        } else {
            // burn's module (unit scale, no shift), then the per-channel affine.
            InstanceNormConfig::new(c)
                .init(&device) // no weights: unit scale, no shift, nothing drawn
                .forward(xt.clone())
                .mul(gamma.clone().reshape([1, c, 1, 1]))
                .add(beta.clone().reshape([1, c, 1, 1]))
        };
        let r = random(y.dims(), 16, &device);
        let g = (y.clone() * r).sum().backward();
        (
            y,
            xt.grad(&g).unwrap(),
            gamma.grad(&g).unwrap(),
            beta.grad(&g).unwrap(),
        )
    };
    let (a, b) = (run(true), run(false));
    assert_close("output", shape, a.0, b.0);
    assert_close("input gradient", shape, a.1, b.1);
    assert_close("gamma gradient", shape, a.2, b.2);
    assert_close("beta gradient", shape, a.3, b.3);
}

/// [`check`] of one `LeakyRelu` shape.
fn check_leaky_relu(shape: &OpShape) {
    let OpShape::LeakyRelu { shape: dims, slope } = shape else {
        unreachable!("check_leaky_relu checks LeakyRelu shapes")
    };
    let device = Device::flex().autodiff();
    // The activations the networks use are on 2-D and 4-D tensors.
    fn run<const D: usize>(
        dims: [usize; D],
        slope: f32,
        ours: bool,
        device: &Device,
    ) -> (Tensor<D>, Tensor<D>) {
        let xt = random(dims, 11, device).require_grad();
        let y = if ours {
            ops::leaky_relu(xt.clone(), slope)
        } else if slope == 0.0 {
            burn::tensor::activation::relu(xt.clone())
        } else {
            burn::tensor::activation::leaky_relu(xt.clone(), f64::from(slope))
        };
        let r = random(dims, 12, device);
        let g = (y.clone() * r).sum().backward();
        (y, xt.grad(&g).unwrap())
    }
    match dims.len() {
        2 => {
            let d = [dims[0], dims[1]];
            let (a, b) = (
                run(d, *slope, true, &device),
                run(d, *slope, false, &device),
            );
            assert_close("output", shape, a.0, b.0);
            assert_close("input gradient", shape, a.1, b.1);
        }
        4 => {
            let d = [dims[0], dims[1], dims[2], dims[3]];
            let (a, b) = (
                run(d, *slope, true, &device),
                run(d, *slope, false, &device),
            );
            assert_close("output", shape, a.0, b.0);
            assert_close("input gradient", shape, a.1, b.1);
        }
        n => panic!("no reference check for rank-{n} activations"),
    }
}

fn check_all(network: &str, shapes: &[OpShape]) {
    assert!(
        !shapes.is_empty(),
        "{network} recorded no aviary operations"
    );
    for s in shapes {
        check(s);
    }
    eprintln!("{network}: {} operation shapes agree", shapes.len());
}

/// Two training steps of `step` on a fresh optimiser (the second one sees trained weights).
fn record_training(step: impl FnMut()) -> Vec<OpShape> {
    let mut step = step;
    ops::record_shapes(|| {
        step();
        step();
    })
    .1
}

#[test]
fn resnet8_kernels_agree_with_burn_on_every_shape() {
    let device = Device::flex().autodiff();
    for cfg in [ResNet8Config::default(), ResNet8Config::renderer_size()] {
        let mut model = aviary_learners::seeded_init::seeded(&device, 1, |d| cfg.init(d));
        let mut optim = AdamConfig::new().init();
        // Batch 8: the small residual layers' weight gradients then come from groups of two
        // images (`kernels::grouped_weight_grad`), the path training takes.
        let x = random([8, 4, cfg.height, cfg.width], 20, &device);
        let labels: Vec<i64> = (0..8 * 18).map(|i| (i * 7 % 100) as i64).collect();
        let y = Tensor::<2, Int>::from_data(TensorData::new(labels, [8, 18]), &device);
        let shapes = record_training(|| {
            let loss = binned_cross_entropy(model.forward(x.clone()), y.clone());
            let grads = GradientsParams::from_grads(loss.backward(), &model);
            model = optim.step(1e-3, model.clone(), grads);
        });
        check_all("ResNet8", &shapes);
    }
}

#[test]
fn unet_kernels_agree_with_burn_on_every_shape() {
    let device = Device::flex().autodiff();
    let mut model =
        aviary_learners::seeded_init::seeded(&device, 2, |d| UNetConfig::default().init(d));
    let mut optim = AdamConfig::new().init();
    let x = random([2, 3, 64, 64], 21, &device);
    let t = random([2, 1, 64, 64], 22, &device)
        .greater_elem(0.6)
        .float();
    let shapes = record_training(|| {
        let loss = bce_with_logits(model.forward(x.clone()), t.clone());
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = optim.step(1e-3, model.clone(), grads);
    });
    check_all("U-Net", &shapes);
}

#[test]
fn lingunet_kernels_agree_with_burn_on_every_shape() {
    let (_, shapes) = ops::record_shapes(|| bench::lingunet_train(&Device::flex(), 0.0));
    check_all("LingUNet", &shapes);
}

#[test]
fn pvn2_stage1_kernels_agree_with_burn_on_every_shape() {
    let (_, shapes) = ops::record_shapes(|| bench::stage1_train(&Device::flex(), 0.0));
    check_all("PVN2 Stage 1", &shapes);
}

#[test]
fn pvn2_control_kernels_agree_with_burn_on_every_shape() {
    let device = Device::flex().autodiff();
    let mut model = aviary_learners::seeded_init::seeded(&device, 3, ControlNet::new);
    let mut optim = AdamConfig::new().init();
    let b = 8;
    let input = ControlInput {
        visitation: random([b, 2, 16, 16], 23, &device).abs(),
        structure: random([b, 2, 16, 16], 24, &device).abs(),
        outside: random([b, 2], 25, &device).abs(),
    };
    let actions: Vec<[f32; 3]> = (0..b)
        .map(|i| [0.5, 0.1 * i as f32, (i % 2) as f32])
        .collect();
    let targets = bc_targets(&actions, &device);
    let shapes = record_training(|| {
        let loss = bc_loss(&model.forward(&input), targets.clone());
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = optim.step(1e-3, model.clone(), grads);
    });
    check_all("PVN2 control net", &shapes);
}
