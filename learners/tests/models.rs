//! The networks: shapes, sizes, and learning a small fixed batch.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Int, Tensor, TensorData};

use aviary_learners::checkpoint::trainable_parameters;
use aviary_learners::losses::{bce_with_logits, binned_cross_entropy};
use aviary_learners::resnet8::ResNet8Config;
use aviary_learners::unet::UNetConfig;

fn rand_data(n: usize, seed: u64) -> Vec<f32> {
    let mut s = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (0..n)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 33) as f32) / (1u64 << 31) as f32
        })
        .collect()
}

#[test]
fn resnet8_shapes_and_parameter_count() {
    let device = Device::flex();
    let m = aviary_learners::seeded_init::seeded(&device, 1, |d| ResNet8Config::default().init(d));
    assert_eq!(trainable_parameters(&m), 879_072);
    let x = Tensor::<4>::from_data(
        TensorData::new(rand_data(2 * 4 * 64 * 64, 1), [2, 4, 64, 64]),
        &device,
    );
    assert_eq!(m.forward(x).dims(), [2, 1800]);
    let r = aviary_learners::seeded_init::seeded(&device, 2, |d| {
        ResNet8Config::renderer_size().init(d)
    });
    let x = Tensor::<4>::from_data(
        TensorData::new(rand_data(4 * 96 * 128, 2), [1, 4, 96, 128]),
        &device,
    );
    assert_eq!(r.forward(x).dims(), [1, 1800]);
}

#[test]
fn unet_shapes_and_parameter_count() {
    let device = Device::flex();
    let m = aviary_learners::seeded_init::seeded(&device, 3, |d| UNetConfig::default().init(d));
    assert_eq!(trainable_parameters(&m), 117_041);
    let x = Tensor::<4>::from_data(
        TensorData::new(rand_data(2 * 3 * 64 * 64, 3), [2, 3, 64, 64]),
        &device,
    );
    assert_eq!(m.forward(x).dims(), [2, 1, 64, 64]);
}

#[test]
fn resnet8_overfits_a_fixed_batch() {
    let device = Device::flex().autodiff();
    let mut model =
        aviary_learners::seeded_init::seeded(&device, 4, |d| ResNet8Config::default().init(d));
    let mut optim = AdamConfig::new().init();
    let x = Tensor::<4>::from_data(
        TensorData::new(rand_data(8 * 4 * 64 * 64, 5), [8, 4, 64, 64]),
        &device,
    );
    let labels: Vec<i64> = rand_data(8 * 18, 6)
        .iter()
        .map(|v| (v * 100.0) as i64 % 100)
        .collect();
    let y = Tensor::<2, Int>::from_data(TensorData::new(labels, [8, 18]), &device);
    let mut first = None;
    let mut last = f32::MAX;
    for step in 0..60 {
        let loss = binned_cross_entropy(model.forward(x.clone()), y.clone());
        last = loss.clone().into_scalar();
        first.get_or_insert(last);
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = optim.step(1e-3, model, grads);
        if last < 0.1 {
            println!("resnet8 reached {last} after {step} steps");
            break;
        }
    }
    // Uniform guessing costs ln(100) = 4.6 per classification.
    assert!(first.unwrap_or(0.0) > 4.0, "initial loss {first:?}");
    assert!(last < 0.1, "loss {last} after 60 steps");
}

#[test]
fn unet_overfits_a_fixed_batch() {
    let device = Device::flex().autodiff();
    let small = UNetConfig {
        height: 32,
        width: 32,
        ..UNetConfig::default()
    };
    let mut model = aviary_learners::seeded_init::seeded(&device, 5, |d| small.init(d));
    let mut optim = AdamConfig::new().init();
    let imgs = rand_data(4 * 3 * 32 * 32, 7);
    // Target: pixels whose red channel exceeds 0.5 (a function of the input the net can learn).
    let masks: Vec<f32> = (0..4 * 32 * 32)
        .map(|i| {
            let (b, p) = (i / 1024, i % 1024);
            if imgs[b * 3 * 1024 + p] > 0.5 {
                1.0
            } else {
                0.0
            }
        })
        .collect();
    let x = Tensor::<4>::from_data(TensorData::new(imgs, [4, 3, 32, 32]), &device);
    let y = Tensor::<4>::from_data(TensorData::new(masks, [4, 1, 32, 32]), &device);
    let mut last = f32::MAX;
    for _ in 0..150 {
        let loss = bce_with_logits(model.forward(x.clone()), y.clone());
        last = loss.clone().into_scalar();
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = optim.step(3e-3, model, grads);
        if last < 0.1 {
            break;
        }
    }
    assert!(last < 0.1, "BCE {last} after 150 steps");
    let _ = model.num_params();
}

/// aviary's convolution kernels give burn's results: outputs and every gradient.
#[test]
fn aviary_convolutions_agree_with_burn() {
    use aviary_learners::layers;
    use burn::nn::PaddingConfig2d;
    use burn::nn::conv::{Conv2dConfig, ConvTranspose2dConfig};
    let device = Device::flex().autodiff();
    let cases = [
        ([2, 4, 13, 11], [6, 4], [5, 5], [2, 2], 2usize),
        ([3, 3, 8, 8], [5, 3], [3, 3], [1, 1], 1),
        ([2, 6, 9, 9], [4, 6], [1, 1], [2, 2], 0),
    ];
    for (shape, ch, k, s, p) in cases {
        let conv = aviary_learners::seeded_init::seeded(&device, 6, |d| {
            Conv2dConfig::new([ch[1], ch[0]], k)
                .with_stride(s)
                .with_padding(PaddingConfig2d::Explicit(p, p, p, p))
                .init(d)
        });
        let n: usize = shape.iter().product();
        let xd = TensorData::new(rand_data(n, 11), shape);
        let x1 = Tensor::<4>::from_data(xd.clone(), &device).require_grad();
        let x2 = Tensor::<4>::from_data(xd, &device).require_grad();
        let ours = layers::conv2d(&conv, x1.clone());
        let theirs = conv.forward(x2.clone());
        ours.to_data()
            .assert_approx_eq::<f32>(&theirs.to_data(), burn::tensor::Tolerance::absolute(1e-4));
        let g1 = (ours.clone() * ours).sum().backward();
        let g2 = (theirs.clone() * theirs).sum().backward();
        x1.grad(&g1).unwrap().to_data().assert_approx_eq::<f32>(
            &x2.grad(&g2).unwrap().to_data(),
            burn::tensor::Tolerance::absolute(1e-3),
        );
        conv.weight
            .grad(&g1)
            .unwrap()
            .to_data()
            .assert_approx_eq::<f32>(
                &conv.weight.grad(&g2).unwrap().to_data(),
                burn::tensor::Tolerance::absolute(1e-2),
            );
        let b = conv.bias.as_ref().unwrap();
        b.grad(&g1).unwrap().to_data().assert_approx_eq::<f32>(
            &b.grad(&g2).unwrap().to_data(),
            burn::tensor::Tolerance::absolute(1e-2),
        );
    }
    // Transposed convolution (the U-Net's up-sampling).
    let up = aviary_learners::seeded_init::seeded(&device, 7, |d| {
        ConvTranspose2dConfig::new([6, 3], [2, 2])
            .with_stride([2, 2])
            .init(d)
    });
    let xd = TensorData::new(rand_data(2 * 6 * 5 * 7, 12), [2, 6, 5, 7]);
    let x1 = Tensor::<4>::from_data(xd.clone(), &device).require_grad();
    let x2 = Tensor::<4>::from_data(xd, &device).require_grad();
    let ours = layers::conv_transpose2d(&up, x1.clone());
    let theirs = up.forward(x2.clone());
    assert_eq!(ours.dims(), [2, 3, 10, 14]);
    ours.to_data()
        .assert_approx_eq::<f32>(&theirs.to_data(), burn::tensor::Tolerance::absolute(1e-4));
    let g1 = (ours.clone() * ours).sum().backward();
    let g2 = (theirs.clone() * theirs).sum().backward();
    x1.grad(&g1).unwrap().to_data().assert_approx_eq::<f32>(
        &x2.grad(&g2).unwrap().to_data(),
        burn::tensor::Tolerance::absolute(1e-3),
    );
    up.weight
        .grad(&g1)
        .unwrap()
        .to_data()
        .assert_approx_eq::<f32>(
            &up.weight.grad(&g2).unwrap().to_data(),
            burn::tensor::Tolerance::absolute(1e-2),
        );
}

/// aviary's max-pool kernel gives burn's outputs and input gradients, padded or not.
#[test]
fn aviary_max_pool_agrees_with_burn() {
    use aviary_learners::layers;
    use burn::nn::PaddingConfig2d;
    use burn::nn::pool::MaxPool2dConfig;
    let device = Device::flex().autodiff();
    let cases = [
        ([2, 3, 13, 11], [3, 3], [2, 2], 1usize),
        ([1, 4, 8, 8], [2, 2], [2, 2], 0),
        ([2, 2, 7, 9], [3, 3], [1, 1], 1),
    ];
    for (shape, k, s, p) in cases {
        let pool = MaxPool2dConfig::new(k)
            .with_strides(s)
            .with_padding(PaddingConfig2d::Explicit(p, p, p, p))
            .init();
        let n: usize = shape.iter().product();
        // Values in [-1, 0): a zero-padded pool would wrongly pick the padding.
        let data: Vec<f32> = rand_data(n, 21).into_iter().map(|v| v - 1.0).collect();
        let xd = TensorData::new(data, shape);
        let x1 = Tensor::<4>::from_data(xd.clone(), &device).require_grad();
        let x2 = Tensor::<4>::from_data(xd, &device).require_grad();
        let ours = layers::max_pool2d(&pool, x1.clone());
        let theirs = pool.forward(x2.clone());
        assert_eq!(ours.dims(), theirs.dims());
        ours.to_data()
            .assert_approx_eq::<f32>(&theirs.to_data(), burn::tensor::Tolerance::absolute(1e-6));
        let g1 = (ours.clone() * ours).sum().backward();
        let g2 = (theirs.clone() * theirs).sum().backward();
        x1.grad(&g1).unwrap().to_data().assert_approx_eq::<f32>(
            &x2.grad(&g2).unwrap().to_data(),
            burn::tensor::Tolerance::absolute(1e-5),
        );
    }
}

/// In training, aviary's fused batch norm + ReLU updates the running statistics exactly as
/// burn's `BatchNorm` does, and gives its output.
#[test]
fn fused_batch_norm_updates_running_statistics_like_burn() {
    use aviary_learners::layers;
    use burn::nn::BatchNormConfig;
    let device = Device::flex().autodiff();
    let ours = BatchNormConfig::new(3).init(&device); // constants: nothing drawn
    let theirs = ours.clone();
    let xd = TensorData::new(rand_data(2 * 3 * 5 * 4, 31), [2, 3, 5, 4]);
    let x = Tensor::<4>::from_data(xd, &device);
    let y1 = layers::batch_norm_relu(&ours, x.clone());
    let y2 = burn::tensor::activation::relu(theirs.forward(x));
    y1.to_data()
        .assert_approx_eq::<f32>(&y2.to_data(), burn::tensor::Tolerance::absolute(1e-5));
    for (a, b) in [
        (ours.running_mean.value(), theirs.running_mean.value()),
        (ours.running_var.value(), theirs.running_var.value()),
    ] {
        a.to_data()
            .assert_approx_eq::<f32>(&b.to_data(), burn::tensor::Tolerance::absolute(1e-6));
    }
    let moved: f32 = ours.running_mean.value().abs().sum().into_scalar();
    assert!(moved > 1e-3, "running mean did not move");
}
