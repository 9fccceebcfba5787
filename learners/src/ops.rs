//! aviary's convolution as a burn backend extension: the [`kernels`](crate::kernels) on burn's
//! `flex` CPU backend, with a hand-written backward pass for autodiff. On other backends (GPU
//! features) the same functions call burn's own convolutions, so model code stays
//! backend-agnostic.

use burn::backend::AutodiffBackend;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::autodiff::{Autodiff, NodeId};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::{FloatTensor, IntTensor};
use burn::backend::{Backend, Dispatch, DispatchDevice, Flex, TensorMetadata, backend_extension};
use burn::tensor::ops::{ConvOptions, ConvTransposeOptions, MaxPoolOptions};
use std::cell::RefCell;

use burn::tensor::{Int, Tensor, TensorData};

use crate::kernels::activation;
use crate::kernels::batch_norm::{self, BnGeometry};
use crate::kernels::conv::{self, ConvGeometry};
use crate::kernels::gather;
use crate::kernels::instance_norm::{self, NormGeometry};
use crate::kernels::pool::{self, PoolGeometry};

/// Convolution hyper-parameters: `[stride, padding, dilation]`, each `[y, x]`.
pub type ConvParams = [[usize; 2]; 3];

/// Pooling hyper-parameters: `[kernel, stride, padding]`, each `[y, x]`.
pub type PoolParams = [[usize; 2]; 3];

/// Convolution operations with aviary's CPU kernels.
#[backend_extension(Flex, Autodiff)]
pub trait AviaryBackend: Backend {
    /// `conv2d(x, weight) + bias` (no groups).
    fn aviary_conv2d(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        params: ConvParams,
    ) -> FloatTensor<Self>;

    /// Gradients of [`AviaryBackend::aviary_conv2d`] for input, weight and bias; skipped
    /// ones (`need = [x, weight]`) are returned as empty tensors.
    fn aviary_conv2d_backward(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        params: ConvParams,
        need: [bool; 2],
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>);

    /// `leaky_relu(conv2d(x, weight) + bias, slope)` in one pass (slope 0: ReLU).
    fn aviary_conv2d_act(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        params: ConvParams,
        slope: f32,
    ) -> FloatTensor<Self>;

    /// Gradients of [`AviaryBackend::aviary_conv2d_act`] from its output `y`, as
    /// [`AviaryBackend::aviary_conv2d_backward`]'s.
    #[allow(clippy::too_many_arguments)]
    fn aviary_conv2d_act_backward(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        y: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        params: ConvParams,
        slope: f32,
        need: [bool; 2],
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>);

    /// Transposed convolution with weight `[cin, cout, kh, kw]` plus bias, output `out_hw`.
    fn aviary_conv_transpose2d(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        params: ConvParams,
        out_hw: [usize; 2],
    ) -> FloatTensor<Self>;

    /// Gradients of [`AviaryBackend::aviary_conv_transpose2d`] for input, weight and bias.
    fn aviary_conv_transpose2d_backward(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        params: ConvParams,
        need: [bool; 2],
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>);

    /// Max pooling (padding counts as minus infinity): outputs and the index of each window's
    /// winner within its plane.
    fn aviary_max_pool2d(
        x: FloatTensor<Self>,
        params: PoolParams,
    ) -> (FloatTensor<Self>, IntTensor<Self>);

    /// Gradient of [`AviaryBackend::aviary_max_pool2d`] for an input of `shape`.
    fn aviary_max_pool2d_backward(
        grad: FloatTensor<Self>,
        indices: IntTensor<Self>,
        shape: [usize; 4],
        params: PoolParams,
    ) -> FloatTensor<Self>;

    /// Instance normalisation of `x = [b, c, h, w]` with per-channel `gamma` and `beta`:
    /// the output, the standardised input and each plane's `1 / sqrt(var + eps)` (`[b * c]`).
    fn aviary_instance_norm(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        eps: f32,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>);

    /// Gradients `(dx, dgamma, dbeta)` of [`AviaryBackend::aviary_instance_norm`] from what
    /// its forward pass returned.
    fn aviary_instance_norm_backward(
        grad: FloatTensor<Self>,
        normalised: FloatTensor<Self>,
        inv_std: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>);

    /// Batch normalisation with the batch's statistics, then a leaky ReLU with `slope` if
    /// any: the output, the standardised input, and the per-channel mean, biased variance and
    /// `1 / sqrt(var + eps)`.
    #[allow(clippy::type_complexity)]
    fn aviary_batch_norm_train(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        eps: f32,
        slope: Option<f32>,
    ) -> (
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
    );

    /// Gradients `(dx, dgamma, dbeta)` of [`AviaryBackend::aviary_batch_norm_train`].
    fn aviary_batch_norm_train_backward(
        grad: FloatTensor<Self>,
        output: FloatTensor<Self>,
        normalised: FloatTensor<Self>,
        inv_std: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        slope: Option<f32>,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>);

    /// Weighted gathers along rows: `out[c, i] = sum_k weights[k, i] * source[c, taps[k, i]]`
    /// for `source` `[c, m]`, `taps` and `weights` `[k, n]`; `out` is `[c, n]`.
    fn aviary_gather_weighted(
        source: FloatTensor<Self>,
        taps: IntTensor<Self>,
        weights: FloatTensor<Self>,
    ) -> FloatTensor<Self>;

    /// Gradient of [`AviaryBackend::aviary_gather_weighted`] for a source row of `m` elements.
    fn aviary_gather_weighted_backward(
        grad: FloatTensor<Self>,
        taps: IntTensor<Self>,
        weights: FloatTensor<Self>,
        m: usize,
    ) -> FloatTensor<Self>;

    /// Leaky ReLU with `slope` in `[0, 1]` (ReLU at 0), in place where `x` is not shared.
    fn aviary_leaky_relu(x: FloatTensor<Self>, slope: f32) -> FloatTensor<Self>;

    /// Gradient of [`AviaryBackend::aviary_leaky_relu`] from its output `y`.
    fn aviary_leaky_relu_backward(
        y: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        slope: f32,
    ) -> FloatTensor<Self>;
}

fn dims4(t: &FlexTensor) -> [usize; 4] {
    let s = t.shape();
    [s[0], s[1], s[2], s[3]]
}

fn values(t: &FlexTensor) -> FlexTensor {
    if t.is_contiguous() {
        t.clone()
    } else {
        t.to_contiguous()
    }
}

fn slice(t: &FlexTensor) -> &[f32] {
    // Flex stores f32 tensors as f32; anything else is a caller error the kernels cannot serve.
    t.as_slice::<f32>().unwrap_or(&[])
}

/// `t` itself when this is its only handle and it covers its whole (contiguous) storage, so a
/// kernel may overwrite it; otherwise a private contiguous copy.
fn writable(t: FlexTensor) -> FlexTensor {
    let whole = t.is_contiguous()
        && t.is_unique()
        && t.as_slice::<f32>().map(<[f32]>::len) == Some(t.storage::<f32>().len());
    if whole {
        t
    } else {
        tensor(slice(&values(&t)).to_vec(), t.shape().to_vec())
    }
}

/// The elements of a tensor made by [`writable`].
fn slice_mut(t: &mut FlexTensor) -> &mut [f32] {
    t.try_storage_mut::<f32>().unwrap_or(&mut [])
}

fn tensor(data: Vec<f32>, shape: Vec<usize>) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(data, shape))
}

/// The rows of `taps` (`[k, n]`, any integer type; negative entries as 0) and `weights`.
fn tap_rows(taps: &FlexTensor, weights: &FlexTensor) -> (Vec<Vec<usize>>, Vec<Vec<f32>>) {
    let taps = values(taps);
    let weights = values(weights);
    let n = taps.shape().last().copied().unwrap_or(0).max(1);
    let flat: Vec<usize> = if let Some(v) = taps.as_slice::<i64>() {
        v.iter().map(|t| (*t).max(0) as usize).collect()
    } else if let Some(v) = taps.as_slice::<i32>() {
        v.iter().map(|t| (*t).max(0) as usize).collect()
    } else {
        panic!("aviary gather: taps must be an integer tensor")
    };
    let rows = flat.chunks(n).map(<[usize]>::to_vec).collect();
    let w = slice(&weights).chunks(n).map(<[f32]>::to_vec).collect();
    (rows, w)
}

fn bn_geometry(shape: &[usize]) -> BnGeometry {
    match shape {
        [b, c, rest @ ..] if !rest.is_empty() => BnGeometry {
            batch: *b,
            channels: *c,
            pixels: rest.iter().product(),
        },
        _ => panic!("aviary batch_norm: input {shape:?} is not [b, c, ...]"),
    }
}

fn norm_geometry(shape: &[usize]) -> NormGeometry {
    match shape {
        [b, c, rest @ ..] if !rest.is_empty() => NormGeometry {
            batch: *b,
            channels: *c,
            pixels: rest.iter().product(),
        },
        _ => panic!("aviary instance_norm: input {shape:?} is not [b, c, ...]"),
    }
}

fn pool_geometry(x: [usize; 4], params: PoolParams) -> PoolGeometry {
    let [kernel, stride, padding] = params;
    match PoolGeometry::new(x, kernel, stride, padding) {
        Ok(g) => g,
        Err(e) => panic!("aviary max_pool2d: {e}"),
    }
}

/// Geometry of the convolution whose input is `x` and weight `w` (`[cout, cin, kh, kw]`).
fn geometry(x: [usize; 4], w: [usize; 4], params: ConvParams) -> ConvGeometry {
    let [stride, padding, dilation] = params;
    // Shapes reaching here passed burn's own checks in the model; a mismatch is a bug.
    match ConvGeometry::new(x, w, stride, padding, dilation) {
        Ok(g) => g,
        Err(e) => panic!("aviary conv2d: {e}"),
    }
}

impl AviaryBackend for Flex {
    fn aviary_conv2d(
        x: FlexTensor,
        weight: FlexTensor,
        bias: FlexTensor,
        params: ConvParams,
    ) -> FlexTensor {
        let (x, weight, bias) = (values(&x), values(&weight), values(&bias));
        let g = geometry(dims4(&x), dims4(&weight), params);
        let out = conv::forward(slice(&x), slice(&weight), Some(slice(&bias)), &g);
        tensor(out, vec![g.batch, g.cout, g.oh, g.ow])
    }

    fn aviary_conv2d_backward(
        x: FlexTensor,
        weight: FlexTensor,
        grad: FlexTensor,
        params: ConvParams,
        need: [bool; 2],
    ) -> (FlexTensor, FlexTensor, FlexTensor) {
        let (x, weight, grad) = (values(&x), values(&weight), values(&grad));
        let g = geometry(dims4(&x), dims4(&weight), params);
        let dx = if need[0] {
            tensor(
                conv::backward_data(slice(&grad), slice(&weight), &g),
                vec![g.batch, g.cin, g.h, g.w],
            )
        } else {
            tensor(Vec::new(), vec![0])
        };
        let (dw, db) = conv::backward_weight(slice(&x), slice(&grad), &g);
        (
            dx,
            tensor(dw, vec![g.cout, g.cin, g.kh, g.kw]),
            tensor(db, vec![g.cout]),
        )
    }

    fn aviary_conv2d_act(
        x: FlexTensor,
        weight: FlexTensor,
        bias: FlexTensor,
        params: ConvParams,
        slope: f32,
    ) -> FlexTensor {
        let (x, weight, bias) = (values(&x), values(&weight), values(&bias));
        let g = geometry(dims4(&x), dims4(&weight), params);
        let out = conv::forward_activated(
            slice(&x),
            slice(&weight),
            Some(slice(&bias)),
            Some(slope),
            &g,
        );
        tensor(out, vec![g.batch, g.cout, g.oh, g.ow])
    }

    fn aviary_conv2d_act_backward(
        x: FlexTensor,
        weight: FlexTensor,
        y: FlexTensor,
        grad: FlexTensor,
        params: ConvParams,
        slope: f32,
        need: [bool; 2],
    ) -> (FlexTensor, FlexTensor, FlexTensor) {
        let grad = Self::aviary_leaky_relu_backward(y, grad, slope);
        Self::aviary_conv2d_backward(x, weight, grad, params, need)
    }

    fn aviary_conv_transpose2d(
        x: FlexTensor,
        weight: FlexTensor,
        bias: FlexTensor,
        params: ConvParams,
        out_hw: [usize; 2],
    ) -> FlexTensor {
        let (x, weight, bias) = (values(&x), values(&weight), values(&bias));
        let [b, cin, _, _] = dims4(&x);
        let [wcin, cout, kh, kw] = dims4(&weight);
        assert_eq!(cin, wcin, "aviary conv_transpose2d: channel mismatch");
        // The transposed convolution is the input gradient of the convolution from its output
        // (cout channels, out_hw) to its input (cin channels), which has the same weight.
        let g = geometry([b, cout, out_hw[0], out_hw[1]], [cin, cout, kh, kw], params);
        let mut out = conv::backward_data(slice(&x), slice(&weight), &g);
        let n = out_hw[0] * out_hw[1];
        for img in out.chunks_exact_mut(cout * n) {
            for (plane, bv) in img.chunks_exact_mut(n).zip(slice(&bias)) {
                plane.iter_mut().for_each(|v| *v += bv);
            }
        }
        tensor(out, vec![b, cout, out_hw[0], out_hw[1]])
    }

    fn aviary_conv_transpose2d_backward(
        x: FlexTensor,
        weight: FlexTensor,
        grad: FlexTensor,
        params: ConvParams,
        need: [bool; 2],
    ) -> (FlexTensor, FlexTensor, FlexTensor) {
        let (x, weight, grad) = (values(&x), values(&weight), values(&grad));
        let [b, cin, h, w] = dims4(&x);
        let [_, cout, kh, kw] = dims4(&weight);
        let [_, _, oh, ow] = dims4(&grad);
        let g = geometry([b, cout, oh, ow], [cin, cout, kh, kw], params);
        let dx = if need[0] {
            tensor(
                conv::forward(slice(&grad), slice(&weight), None, &g),
                vec![b, cin, h, w],
            )
        } else {
            tensor(Vec::new(), vec![0])
        };
        // dW[cin, cout] = sum over images of x_b (the conv's output gradient) times the im2col
        // of grad_b (the conv's input).
        let (dw, _) = conv::backward_weight(slice(&grad), slice(&x), &g);
        let n = oh * ow;
        let mut db = vec![0f32; cout];
        for img in slice(&grad).chunks_exact(cout * n) {
            for (d, plane) in db.iter_mut().zip(img.chunks_exact(n)) {
                *d += plane.iter().sum::<f32>();
            }
        }
        (
            dx,
            tensor(dw, vec![cin, cout, kh, kw]),
            tensor(db, vec![cout]),
        )
    }

    fn aviary_max_pool2d(x: FlexTensor, params: PoolParams) -> (FlexTensor, FlexTensor) {
        let x = values(&x);
        let shape = dims4(&x);
        let g = pool_geometry(shape, params);
        let (out, arg) = pool::forward(slice(&x), &g);
        let arg: Vec<i32> = arg.into_iter().map(|a| a as i32).collect();
        (
            tensor(out, vec![shape[0], shape[1], g.oh, g.ow]),
            FlexTensor::from_data(TensorData::new(arg, vec![shape[0], shape[1], g.oh, g.ow])),
        )
    }

    fn aviary_max_pool2d_backward(
        grad: FlexTensor,
        indices: FlexTensor,
        shape: [usize; 4],
        params: PoolParams,
    ) -> FlexTensor {
        let (grad, indices) = (values(&grad), values(&indices));
        let g = pool_geometry(shape, params);
        let arg: Vec<u32> = indices
            .as_slice::<i32>()
            .unwrap_or(&[])
            .iter()
            .map(|a| *a as u32)
            .collect();
        tensor(pool::backward(slice(&grad), &arg, &g), shape.to_vec())
    }

    fn aviary_instance_norm(
        x: FlexTensor,
        gamma: FlexTensor,
        beta: FlexTensor,
        eps: f32,
    ) -> (FlexTensor, FlexTensor, FlexTensor) {
        let (x, gamma, beta) = (values(&x), values(&gamma), values(&beta));
        let shape = x.shape().to_vec();
        let g = norm_geometry(&shape);
        let (y, saved) = instance_norm::forward(slice(&x), slice(&gamma), slice(&beta), eps, &g);
        (
            tensor(y, shape.clone()),
            tensor(saved.normalised, shape),
            tensor(saved.inv_std, vec![g.batch * g.channels]),
        )
    }

    fn aviary_instance_norm_backward(
        grad: FlexTensor,
        normalised: FlexTensor,
        inv_std: FlexTensor,
        gamma: FlexTensor,
    ) -> (FlexTensor, FlexTensor, FlexTensor) {
        let (grad, normalised) = (values(&grad), values(&normalised));
        let (inv_std, gamma) = (values(&inv_std), values(&gamma));
        let shape = grad.shape().to_vec();
        let g = norm_geometry(&shape);
        let (dx, dgamma, dbeta) = instance_norm::backward(
            slice(&grad),
            slice(&normalised),
            slice(&inv_std),
            slice(&gamma),
            &g,
        );
        (
            tensor(dx, shape),
            tensor(dgamma, vec![g.channels]),
            tensor(dbeta, vec![g.channels]),
        )
    }

    fn aviary_batch_norm_train(
        x: FlexTensor,
        gamma: FlexTensor,
        beta: FlexTensor,
        eps: f32,
        slope: Option<f32>,
    ) -> (FlexTensor, FlexTensor, FlexTensor, FlexTensor, FlexTensor) {
        let (x, gamma, beta) = (values(&x), values(&gamma), values(&beta));
        let shape = x.shape().to_vec();
        let g = bn_geometry(&shape);
        let f = batch_norm::forward_train(slice(&x), slice(&gamma), slice(&beta), eps, slope, &g);
        let c = g.channels;
        (
            tensor(f.output, shape.clone()),
            tensor(f.normalised, shape),
            tensor(f.mean, vec![c]),
            tensor(f.variance, vec![c]),
            tensor(f.inv_std, vec![c]),
        )
    }

    fn aviary_batch_norm_train_backward(
        grad: FlexTensor,
        output: FlexTensor,
        normalised: FlexTensor,
        inv_std: FlexTensor,
        gamma: FlexTensor,
        slope: Option<f32>,
    ) -> (FlexTensor, FlexTensor, FlexTensor) {
        let (grad, output, normalised) = (values(&grad), values(&output), values(&normalised));
        let (inv_std, gamma) = (values(&inv_std), values(&gamma));
        let shape = grad.shape().to_vec();
        let g = bn_geometry(&shape);
        let (dx, dgamma, dbeta) = batch_norm::backward(
            slice(&grad),
            slice(&output),
            slice(&normalised),
            slice(&inv_std),
            slice(&gamma),
            slope,
            &g,
        );
        (
            tensor(dx, shape),
            tensor(dgamma, vec![g.channels]),
            tensor(dbeta, vec![g.channels]),
        )
    }

    fn aviary_gather_weighted(
        source: FlexTensor,
        taps: FlexTensor,
        weights: FlexTensor,
    ) -> FlexTensor {
        let source = values(&source);
        let shape = source.shape().to_vec();
        let (c, m) = (shape[0], shape[1]);
        let (taps, weights) = tap_rows(&taps, &weights);
        let n = taps.first().map_or(0, Vec::len);
        tensor(
            gather::forward(slice(&source), m, &taps, &weights),
            vec![c, n],
        )
    }

    fn aviary_gather_weighted_backward(
        grad: FlexTensor,
        taps: FlexTensor,
        weights: FlexTensor,
        m: usize,
    ) -> FlexTensor {
        let grad = values(&grad);
        let c = grad.shape()[0];
        let (taps, weights) = tap_rows(&taps, &weights);
        tensor(
            gather::backward(slice(&grad), m, &taps, &weights),
            vec![c, m],
        )
    }

    fn aviary_leaky_relu(x: FlexTensor, slope: f32) -> FlexTensor {
        let mut x = writable(x);
        activation::leaky_relu_in_place(slice_mut(&mut x), slope);
        x
    }

    fn aviary_leaky_relu_backward(y: FlexTensor, grad: FlexTensor, slope: f32) -> FlexTensor {
        let y = values(&y);
        let mut grad = writable(grad);
        activation::leaky_relu_backward_in_place(slice(&y), slice_mut(&mut grad), slope);
        grad
    }
}

#[derive(Debug)]
struct InstanceNormBackward;

impl<B: AviaryBackend> Backward<B, 3> for InstanceNormBackward {
    /// The standardised input, the planes' inverse deviations and gamma.
    type State = (FloatTensor<B>, FloatTensor<B>, FloatTensor<B>);

    fn backward(
        self,
        ops: Ops<Self::State, 3>,
        grads: &mut Gradients,
        _checkpointer: &mut Checkpointer,
    ) {
        backward_of_three::<B, _>(ops, grads, |(normalised, inv_std, gamma), grad, _| {
            B::aviary_instance_norm_backward(grad, normalised, inv_std, gamma)
        });
    }
}

#[derive(Debug)]
struct BatchNormTrainBackward;

impl<B: AviaryBackend> Backward<B, 3> for BatchNormTrainBackward {
    /// The output, the standardised input, `1 / sqrt(var + eps)`, gamma, the slope.
    type State = (
        FloatTensor<B>,
        FloatTensor<B>,
        FloatTensor<B>,
        FloatTensor<B>,
        Option<f32>,
    );

    fn backward(
        self,
        ops: Ops<Self::State, 3>,
        grads: &mut Gradients,
        _checkpointer: &mut Checkpointer,
    ) {
        backward_of_three::<B, _>(
            ops,
            grads,
            |(output, normalised, inv_std, gamma, slope), grad, _| {
                B::aviary_batch_norm_train_backward(grad, output, normalised, inv_std, gamma, slope)
            },
        );
    }
}

#[derive(Debug)]
struct GatherWeightedBackward;

impl<B: AviaryBackend> Backward<B, 1> for GatherWeightedBackward {
    /// Taps, weights and the source row length.
    type State = (IntTensor<B>, FloatTensor<B>, usize);

    fn backward(
        self,
        ops: Ops<Self::State, 1>,
        grads: &mut Gradients,
        _checkpointer: &mut Checkpointer,
    ) {
        let [node_source] = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        let (taps, weights, m) = ops.state;
        if let Some(n) = node_source {
            grads.register::<B>(
                n.id,
                B::aviary_gather_weighted_backward(grad, taps, weights, m),
            );
        }
    }
}

#[derive(Debug)]
struct LeakyReluBackward;

impl<B: AviaryBackend> Backward<B, 1> for LeakyReluBackward {
    type State = (FloatTensor<B>, f32);

    fn backward(
        self,
        ops: Ops<Self::State, 1>,
        grads: &mut Gradients,
        _checkpointer: &mut Checkpointer,
    ) {
        let [node_x] = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        let (y, slope) = ops.state;
        if let Some(n) = node_x {
            grads.register::<B>(n.id, B::aviary_leaky_relu_backward(y, grad, slope));
        }
    }
}

/// The gradients of an op's three inputs.
type ThreeGradients<B> = (FloatTensor<B>, FloatTensor<B>, FloatTensor<B>);

/// The backward step of an op of three inputs: `gradients(state, output gradient, which of
/// the first two inputs need theirs)` computes the three inputs' gradients, each registered
/// for its parent if that parent is tracked.
fn backward_of_three<B: Backend, S>(
    ops: Ops<S, 3>,
    grads: &mut Gradients,
    gradients: impl FnOnce(S, FloatTensor<B>, [bool; 2]) -> ThreeGradients<B>,
) {
    let parents = ops.parents;
    let grad = grads.consume::<B>(&ops.node);
    let need = [parents[0].is_some(), parents[1].is_some()];
    let (d0, d1, d2) = gradients(ops.state, grad, need);
    for (parent, value) in parents.into_iter().zip([d0, d1, d2]) {
        if let Some(n) = parent {
            grads.register::<B>(n.id, value);
        }
    }
}

#[derive(Debug)]
struct Conv2dBackward;

impl<B: AviaryBackend> Backward<B, 3> for Conv2dBackward {
    type State = (NodeId, NodeId, ConvParams);

    fn backward(
        self,
        ops: Ops<Self::State, 3>,
        grads: &mut Gradients,
        checkpointer: &mut Checkpointer,
    ) {
        backward_of_three::<B, _>(ops, grads, |(xs, ws, params), grad, need| {
            let x = checkpointer.retrieve_node_output(xs);
            let w = checkpointer.retrieve_node_output(ws);
            B::aviary_conv2d_backward(x, w, grad, params, need)
        });
    }
}

#[derive(Debug)]
struct Conv2dActBackward;

impl<B: AviaryBackend> Backward<B, 3> for Conv2dActBackward {
    /// Input and weight checkpoints, the output, stride/padding/dilation, the slope.
    type State = (NodeId, NodeId, FloatTensor<B>, ConvParams, f32);

    fn backward(
        self,
        ops: Ops<Self::State, 3>,
        grads: &mut Gradients,
        checkpointer: &mut Checkpointer,
    ) {
        backward_of_three::<B, _>(ops, grads, |(xs, ws, y, params, slope), grad, need| {
            let x = checkpointer.retrieve_node_output(xs);
            let w = checkpointer.retrieve_node_output(ws);
            B::aviary_conv2d_act_backward(x, w, y, grad, params, slope, need)
        });
    }
}

#[derive(Debug)]
struct ConvTranspose2dBackward;

impl<B: AviaryBackend> Backward<B, 3> for ConvTranspose2dBackward {
    type State = (NodeId, NodeId, ConvParams);

    fn backward(
        self,
        ops: Ops<Self::State, 3>,
        grads: &mut Gradients,
        checkpointer: &mut Checkpointer,
    ) {
        backward_of_three::<B, _>(ops, grads, |(xs, ws, params), grad, need| {
            let x = checkpointer.retrieve_node_output(xs);
            let w = checkpointer.retrieve_node_output(ws);
            B::aviary_conv_transpose2d_backward(x, w, grad, params, need)
        });
    }
}

#[derive(Debug)]
struct MaxPool2dBackward;

impl<B: AviaryBackend> Backward<B, 1> for MaxPool2dBackward {
    type State = (IntTensor<B>, [usize; 4], PoolParams);

    fn backward(
        self,
        ops: Ops<Self::State, 1>,
        grads: &mut Gradients,
        _checkpointer: &mut Checkpointer,
    ) {
        let [node_x] = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        let (indices, shape, params) = ops.state;
        if let Some(n) = node_x {
            grads.register::<B>(
                n.id,
                B::aviary_max_pool2d_backward(grad, indices, shape, params),
            );
        }
    }
}

/// The forward half of an aviary op on autodiff: prepares the backward step `$backward` over
/// the nodes of `$input`s; when tracked, checkpoints each `$ck = $tensor` first, computes
/// `$out = $compute` on the inner backend and finishes with the backward step's `$state`;
/// when not tracked, computes and finishes. (`C` is the checkpoint strategy in scope.)
macro_rules! autodiff_forward {
    ($backward:expr, [$($input:ident),+], [$($ck:ident = $tensor:ident),*],
     $out:ident = $compute:expr => $state:expr) => {
        match $backward
            .prepare::<C>([$($input.node()),+])
            .compute_bound()
            .stateful()
        {
            #[allow(unused_mut)]
            OpsKind::Tracked(mut prep) => {
                $(let $ck = prep.checkpoint(&$tensor);)*
                let $out = $compute;
                prep.finish($state, $out)
            }
            OpsKind::UnTracked(prep) => prep.finish($compute),
        }
    };
}

/// The `*_backward` methods of an autodiff backend, which its backward nodes never call on
/// it (they call the inner backend's): second-order gradients are not supported.
macro_rules! no_second_order {
    ($(fn $name:ident($($ty:ty),* $(,)?) -> $ret:ty;)*) => {
        $(
            fn $name($(_: $ty),*) -> $ret {
                unimplemented!(concat!("second-order gradients: ", stringify!($name)))
            }
        )*
    };
}

impl<B: AviaryBackend, C: CheckpointStrategy> AviaryBackend for Autodiff<B, C> {
    fn aviary_conv2d(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        params: ConvParams,
    ) -> FloatTensor<Self> {
        autodiff_forward!(
            Conv2dBackward,
            [x, weight, bias],
            [xs = x, ws = weight],
            out = B::aviary_conv2d(
                x.into_primitive(),
                weight.into_primitive(),
                bias.into_primitive(),
                params,
            ) => (xs, ws, params)
        )
    }

    fn aviary_conv2d_act(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        params: ConvParams,
        slope: f32,
    ) -> FloatTensor<Self> {
        autodiff_forward!(
            Conv2dActBackward,
            [x, weight, bias],
            [xs = x, ws = weight],
            y = B::aviary_conv2d_act(
                x.into_primitive(),
                weight.into_primitive(),
                bias.into_primitive(),
                params,
                slope,
            ) => (xs, ws, y.clone(), params, slope)
        )
    }

    fn aviary_conv_transpose2d(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        params: ConvParams,
        out_hw: [usize; 2],
    ) -> FloatTensor<Self> {
        autodiff_forward!(
            ConvTranspose2dBackward,
            [x, weight, bias],
            [xs = x, ws = weight],
            out = B::aviary_conv_transpose2d(
                x.into_primitive(),
                weight.into_primitive(),
                bias.into_primitive(),
                params,
                out_hw,
            ) => (xs, ws, params)
        )
    }

    fn aviary_max_pool2d(
        x: FloatTensor<Self>,
        params: PoolParams,
    ) -> (FloatTensor<Self>, IntTensor<Self>) {
        let shape = {
            let s = x.primitive().shape();
            [s[0], s[1], s[2], s[3]]
        };
        match MaxPool2dBackward
            .prepare::<C>([x.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let (out, indices) = B::aviary_max_pool2d(x.into_primitive(), params);
                (prep.finish((indices.clone(), shape, params), out), indices)
            }
            OpsKind::UnTracked(prep) => {
                let (out, indices) = B::aviary_max_pool2d(x.into_primitive(), params);
                (prep.finish(out), indices)
            }
        }
    }

    fn aviary_instance_norm(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        eps: f32,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>) {
        let gamma_values = gamma.primitive().clone();
        match InstanceNormBackward
            .prepare::<C>([x.node(), gamma.node(), beta.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let (y, normalised, inv_std) = B::aviary_instance_norm(
                    x.into_primitive(),
                    gamma.into_primitive(),
                    beta.into_primitive(),
                    eps,
                );
                let out = prep.finish((normalised.clone(), inv_std.clone(), gamma_values), y);
                (out, Self::from_inner(normalised), Self::from_inner(inv_std))
            }
            OpsKind::UnTracked(prep) => {
                let (y, normalised, inv_std) = B::aviary_instance_norm(
                    x.into_primitive(),
                    gamma.into_primitive(),
                    beta.into_primitive(),
                    eps,
                );
                (
                    prep.finish(y),
                    Self::from_inner(normalised),
                    Self::from_inner(inv_std),
                )
            }
        }
    }

    fn aviary_batch_norm_train(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        eps: f32,
        slope: Option<f32>,
    ) -> (
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
    ) {
        let gamma_values = gamma.primitive().clone();
        let prep = BatchNormTrainBackward
            .prepare::<C>([x.node(), gamma.node(), beta.node()])
            .compute_bound()
            .stateful();
        let (y, normalised, mean, var, inv_std) = B::aviary_batch_norm_train(
            x.into_primitive(),
            gamma.into_primitive(),
            beta.into_primitive(),
            eps,
            slope,
        );
        let out = match prep {
            OpsKind::Tracked(prep) => prep.finish(
                (
                    y.clone(),
                    normalised.clone(),
                    inv_std.clone(),
                    gamma_values,
                    slope,
                ),
                y,
            ),
            OpsKind::UnTracked(prep) => prep.finish(y),
        };
        (
            out,
            Self::from_inner(normalised),
            Self::from_inner(mean),
            Self::from_inner(var),
            Self::from_inner(inv_std),
        )
    }

    fn aviary_gather_weighted(
        source: FloatTensor<Self>,
        taps: IntTensor<Self>,
        weights: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        let m = source.primitive().shape()[1];
        // The weights are constants of the sampling, not trained.
        let weights = weights.into_primitive();
        autodiff_forward!(
            GatherWeightedBackward,
            [source],
            [],
            out = B::aviary_gather_weighted(source.into_primitive(), taps.clone(), weights.clone())
                => (taps, weights, m)
        )
    }

    fn aviary_leaky_relu(x: FloatTensor<Self>, slope: f32) -> FloatTensor<Self> {
        // Compute-bound in burn's sense: the state keeps the output rather than recomputing it.
        autodiff_forward!(
            LeakyReluBackward,
            [x],
            [],
            y = B::aviary_leaky_relu(x.into_primitive(), slope) => (y.clone(), slope)
        )
    }

    // Reached only through the backward nodes, which call the inner backend: second-order
    // gradients are not supported.
    no_second_order! {
        fn aviary_conv2d_backward(FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>, ConvParams, [bool; 2]) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>);
        fn aviary_conv2d_act_backward(FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>, ConvParams, f32, [bool; 2]) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>);
        fn aviary_conv_transpose2d_backward(FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>, ConvParams, [bool; 2]) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>);
        fn aviary_max_pool2d_backward(FloatTensor<Self>, IntTensor<Self>, [usize; 4], PoolParams) -> FloatTensor<Self>;
        fn aviary_instance_norm_backward(FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>);
        fn aviary_batch_norm_train_backward(FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>, Option<f32>) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>);
        fn aviary_gather_weighted_backward(FloatTensor<Self>, IntTensor<Self>, FloatTensor<Self>, usize) -> FloatTensor<Self>;
        fn aviary_leaky_relu_backward(FloatTensor<Self>, FloatTensor<Self>, f32) -> FloatTensor<Self>;
    }
}

/// One call of an aviary operation, as recorded by [`record_shapes`].
#[derive(Debug, Clone, PartialEq)]
pub enum OpShape {
    /// [`conv2d`] of input `x` with weight `w` (`[cout, cin, kh, kw]`).
    Conv2d {
        /// Input shape.
        x: [usize; 4],
        /// Weight shape.
        w: [usize; 4],
        /// Stride, padding, dilation.
        params: ConvParams,
    },
    /// [`conv2d_leaky_relu`] of input `x` with weight `w`.
    Conv2dAct {
        /// Input shape.
        x: [usize; 4],
        /// Weight shape.
        w: [usize; 4],
        /// Stride, padding, dilation.
        params: ConvParams,
        /// Negative slope (0: ReLU).
        slope: f32,
    },
    /// [`conv_transpose2d`] of input `x` with weight `w` (`[cin, cout, kh, kw]`).
    ConvTranspose2d {
        /// Input shape.
        x: [usize; 4],
        /// Weight shape.
        w: [usize; 4],
        /// Stride, padding, dilation.
        params: ConvParams,
        /// Extra output rows and columns.
        padding_out: [usize; 2],
    },
    /// [`max_pool2d`] of input `x`.
    MaxPool2d {
        /// Input shape.
        x: [usize; 4],
        /// Kernel, stride, padding.
        params: PoolParams,
    },
    /// [`batch_norm_train`] of input `x`, then a leaky ReLU with `slope` if any.
    BatchNormTrain {
        /// Input shape.
        x: [usize; 4],
        /// Negative slope of the activation.
        slope: Option<f32>,
    },
    /// [`gather_weighted`] from a `[c, m]` source with `[k, n]` taps.
    GatherWeighted {
        /// Source shape.
        source: [usize; 2],
        /// Tap shape.
        taps: [usize; 2],
    },
    /// [`instance_norm`] of input `x`.
    InstanceNorm {
        /// Input shape.
        x: [usize; 4],
    },
    /// [`leaky_relu`] (or [`relu`], slope 0) of a tensor of `shape`.
    LeakyRelu {
        /// Input shape.
        shape: Vec<usize>,
        /// Negative slope.
        slope: f32,
    },
}

thread_local! {
    /// The shapes seen on this thread while [`record_shapes`] runs on it.
    static RECORDED: RefCell<Option<Vec<OpShape>>> = const { RefCell::new(None) };
}

/// Runs `f` and returns, with its result, every distinct operation shape it sent through this
/// module's functions on this thread (in first-seen order), so reference tests can check the
/// kernels on exactly the shapes the models use. Other threads are not recorded.
pub fn record_shapes<R>(f: impl FnOnce() -> R) -> (R, Vec<OpShape>) {
    RECORDED.with(|r| *r.borrow_mut() = Some(Vec::new()));
    let out = f();
    let seen = RECORDED.with(|r| r.borrow_mut().take()).unwrap_or_default();
    (out, seen)
}

fn record(shape: impl FnOnce() -> OpShape) {
    RECORDED.with(|r| {
        if let Some(seen) = r.borrow_mut().as_mut() {
            let shape = shape();
            if !seen.contains(&shape) {
                seen.push(shape);
            }
        }
    });
}

fn on_flex<const D: usize>(t: &Tensor<D>) -> bool {
    crate::allocator::keep_freed_memory();
    matches!(t.device().inner().as_dispatch(), DispatchDevice::Flex(_))
}

/// `conv2d(x, weight) + bias` with aviary's kernels on the CPU backend, burn's elsewhere.
pub fn conv2d(x: Tensor<4>, weight: Tensor<4>, bias: Tensor<1>, params: ConvParams) -> Tensor<4> {
    record(|| OpShape::Conv2d {
        x: x.dims(),
        w: weight.dims(),
        params,
    });
    if on_flex(&x) {
        Tensor::from_dispatch(Dispatch::aviary_conv2d(
            x.into_dispatch(),
            weight.into_dispatch(),
            bias.into_dispatch(),
            params,
        ))
    } else {
        let [stride, padding, dilation] = params;
        burn::tensor::module::conv2d(
            x,
            weight,
            Some(bias),
            ConvOptions::new(stride, padding, dilation, 1),
        )
    }
}

/// `leaky_relu(conv2d(x, weight) + bias, slope)` (slope in `[0, 1]`; 0 is ReLU) as one
/// operation with aviary's kernels on the CPU backend (the bias and activation in the same
/// pass, the activation's gradient folded into the convolution's), burn's elsewhere.
pub fn conv2d_leaky_relu(
    x: Tensor<4>,
    weight: Tensor<4>,
    bias: Tensor<1>,
    params: ConvParams,
    slope: f32,
) -> Tensor<4> {
    if on_flex(&x) {
        record(|| OpShape::Conv2dAct {
            x: x.dims(),
            w: weight.dims(),
            params,
            slope,
        });
        Tensor::from_dispatch(Dispatch::aviary_conv2d_act(
            x.into_dispatch(),
            weight.into_dispatch(),
            bias.into_dispatch(),
            params,
            slope,
        ))
    } else {
        leaky_relu(conv2d(x, weight, bias, params), slope)
    }
}

/// Transposed convolution (weight `[cin, cout, kh, kw]`) plus bias, with aviary's kernels on
/// the CPU backend, burn's elsewhere.
pub fn conv_transpose2d(
    x: Tensor<4>,
    weight: Tensor<4>,
    bias: Tensor<1>,
    params: ConvParams,
    padding_out: [usize; 2],
) -> Tensor<4> {
    record(|| OpShape::ConvTranspose2d {
        x: x.dims(),
        w: weight.dims(),
        params,
        padding_out,
    });
    let [stride, padding, dilation] = params;
    if on_flex(&x) {
        let [_, _, h, w] = x.dims();
        let [_, _, kh, kw] = weight.dims();
        let out = |size: usize, k: usize, i: usize| {
            (size - 1) * stride[i] + dilation[i] * (k - 1) + padding_out[i] + 1 - 2 * padding[i]
        };
        let out_hw = [out(h, kh, 0), out(w, kw, 1)];
        Tensor::from_dispatch(Dispatch::aviary_conv_transpose2d(
            x.into_dispatch(),
            weight.into_dispatch(),
            bias.into_dispatch(),
            params,
            out_hw,
        ))
    } else {
        burn::tensor::module::conv_transpose2d(
            x,
            weight,
            Some(bias),
            ConvTransposeOptions::new(stride, padding, padding_out, dilation, 1),
        )
    }
}

/// Max pooling with aviary's kernel on the CPU backend, burn's elsewhere.
pub fn max_pool2d(x: Tensor<4>, params: PoolParams) -> Tensor<4> {
    record(|| OpShape::MaxPool2d {
        x: x.dims(),
        params,
    });
    if on_flex(&x) {
        let (out, _) = Dispatch::aviary_max_pool2d(x.into_dispatch(), params);
        Tensor::from_dispatch(out)
    } else {
        let [kernel, stride, padding] = params;
        burn::tensor::module::max_pool2d(
            x,
            MaxPoolOptions::new(kernel)
                .with_stride(stride)
                .with_padding(padding),
        )
    }
}

/// Leaky ReLU (`max(x, slope x)`, `slope` in `[0, 1]`) with aviary's parallel in-place kernel on
/// the CPU backend, burn's elsewhere.
pub fn leaky_relu<const D: usize>(x: Tensor<D>, slope: f32) -> Tensor<D> {
    record(|| OpShape::LeakyRelu {
        shape: x.dims().to_vec(),
        slope,
    });
    if on_flex(&x) {
        Tensor::from_dispatch(Dispatch::aviary_leaky_relu(x.into_dispatch(), slope))
    } else if slope == 0.0 {
        burn::tensor::activation::relu(x)
    } else {
        burn::tensor::activation::leaky_relu(x, f64::from(slope))
    }
}

/// ReLU: [`leaky_relu`] at slope 0.
pub fn relu<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    leaky_relu(x, 0.0)
}

/// Instance normalisation of `x = [b, c, h, w]`: each plane standardised with its own mean
/// and biased variance, then `gamma[c] * . + beta[c]` (burn's `InstanceNorm`), with aviary's
/// kernel on the CPU backend and burn's tensor operations elsewhere.
pub fn instance_norm(x: Tensor<4>, gamma: Tensor<1>, beta: Tensor<1>, eps: f32) -> Tensor<4> {
    record(|| OpShape::InstanceNorm { x: x.dims() });
    if on_flex(&x) {
        let (y, _, _) = Dispatch::aviary_instance_norm(
            x.into_dispatch(),
            gamma.into_dispatch(),
            beta.into_dispatch(),
            eps,
        );
        Tensor::from_dispatch(y)
    } else {
        let [b, c, h, w] = x.dims();
        let flat = x.reshape([b, c, h * w]);
        let centred = flat.clone() - flat.mean_dim(2);
        let var = centred.clone().powi_scalar(2).mean_dim(2);
        let normalised = centred
            .div(var.add_scalar(eps).sqrt())
            .reshape([b, c, h, w]);
        normalised * gamma.reshape([1, c, 1, 1]) + beta.reshape([1, c, 1, 1])
    }
}

/// Weighted gathers along rows, `out[c, i] = sum_k weights[k, i] * source[c, taps[k, i]]`
/// (`source` `[c, m]`, `taps` and `weights` `[k, n]`, taps in `0..m`): aviary's kernel on the
/// CPU backend (gradients flow to `source` only), burn's selects elsewhere.
pub fn gather_weighted(source: Tensor<2>, taps: Tensor<2, Int>, weights: Tensor<2>) -> Tensor<2> {
    record(|| OpShape::GatherWeighted {
        source: source.dims(),
        taps: taps.dims(),
    });
    if on_flex(&source) {
        Tensor::from_dispatch(Dispatch::aviary_gather_weighted(
            source.into_dispatch(),
            taps.into_dispatch(),
            weights.detach().into_dispatch(),
        ))
    } else {
        let [k, n] = taps.dims();
        let mut out: Option<Tensor<2>> = None;
        for r in 0..k {
            let idx = taps.clone().slice([r..r + 1, 0..n]).reshape([n]);
            let w = weights.clone().slice([r..r + 1, 0..n]);
            let part = source.clone().select(1, idx).mul(w);
            out = Some(match out {
                Some(o) => o + part,
                None => part,
            });
        }
        let [c, _] = source.dims();
        out.unwrap_or_else(|| Tensor::zeros([c, n], &source.device()))
    }
}

/// Batch normalisation of `x = [b, c, h, w]` with the batch's statistics (what burn's
/// `BatchNorm` does in training), then `leaky_relu(., slope)` if `slope` is given: the output
/// and the per-channel mean and biased variance (for the running statistics). aviary's kernel
/// on the CPU backend, burn's `batch_norm_train` elsewhere.
pub fn batch_norm_train(
    x: Tensor<4>,
    gamma: Tensor<1>,
    beta: Tensor<1>,
    eps: f32,
    slope: Option<f32>,
) -> (Tensor<4>, Tensor<1>, Tensor<1>) {
    record(|| OpShape::BatchNormTrain { x: x.dims(), slope });
    if on_flex(&x) {
        let (y, _, mean, var, _) = Dispatch::aviary_batch_norm_train(
            x.into_dispatch(),
            gamma.into_dispatch(),
            beta.into_dispatch(),
            eps,
            slope,
        );
        (
            Tensor::from_dispatch(y),
            Tensor::from_dispatch(mean),
            Tensor::from_dispatch(var),
        )
    } else {
        let r = burn::tensor::module::batch_norm_train(x, gamma, beta, f64::from(eps));
        let y = match slope {
            Some(s) => leaky_relu(r.output, s),
            None => r.output,
        };
        (y, r.mean, r.variance)
    }
}
