//! 2-D convolution (NCHW activations, `[cout, cin, kh, kw]` weights, no groups) by im2col and
//! matrix products: forward, input gradient and weight/bias gradients. A transposed
//! convolution is the input gradient of the convolution that has its weight, so the same three
//! kernels serve both.

use rayon::prelude::*;

pub use super::conv_geometry::ConvGeometry;
use super::direct_conv;
use super::gemm::{Mat, matmul};
use super::grouped_weight_grad;
use super::im2col::{col2im, im2col, with_scratch};

/// `conv(x, weight) + bias`: `[b, cout, oh, ow]`, row-major.
pub fn forward(x: &[f32], weight: &[f32], bias: Option<&[f32]>, g: &ConvGeometry) -> Vec<f32> {
    forward_activated(x, weight, bias, None, g)
}

/// `leaky_relu(conv(x, weight) + bias, slope)` with the bias and the activation applied in
/// the same pass over each image's output (`slope` `None`: no activation; 0: ReLU).
pub fn forward_activated(
    x: &[f32],
    weight: &[f32],
    bias: Option<&[f32]>,
    slope: Option<f32>,
    g: &ConvGeometry,
) -> Vec<f32> {
    let (k, n) = (g.k(), g.n());
    assert_eq!(x.len(), g.batch * g.input_len(), "input size");
    assert_eq!(weight.len(), g.cout * k, "weight size");
    let mut out = super::zeroed(g.batch * g.output_len());
    if out.is_empty() {
        return out;
    }
    let intra = g.intra_image_threads();
    if direct_conv::forward_applies(g) {
        let packed = direct_conv::pack_weight(weight, g);
        out.par_chunks_mut(g.output_len())
            .zip(x.par_chunks(g.input_len()))
            .for_each(|(o, xb)| {
                direct_conv::forward_image(xb, &packed, bias, slope, g, o, intra > 1);
            });
        return out;
    }
    let w = Mat::rows(weight, g.cout, k);
    out.par_chunks_mut(g.output_len())
        .zip(x.par_chunks(g.input_len()))
        .for_each(|(o, xb)| {
            if g.pointwise() {
                matmul(o, w, Mat::rows(xb, k, n), false, intra);
            } else {
                with_scratch(k * n, |cols| {
                    im2col(xb, g, cols);
                    matmul(o, w, Mat::rows(cols, k, n), false, intra);
                });
            }
            let zero = vec![0f32; g.cout];
            let b = bias.unwrap_or(&zero);
            match slope {
                Some(s) => {
                    for (row, bv) in o.chunks_exact_mut(n).zip(b) {
                        for v in row {
                            let t = *v + bv;
                            *v = if t < 0.0 { t * s } else { t };
                        }
                    }
                }
                None if bias.is_some() => {
                    for (row, bv) in o.chunks_exact_mut(n).zip(b) {
                        row.iter_mut().for_each(|v| *v += bv);
                    }
                }
                None => {}
            }
        });
    out
}

/// Gradient with respect to the input, `[b, cin, h, w]`, from the output gradient.
///
/// A stride-1 convolution's input gradient is itself a convolution: of the output gradient
/// with the weight flipped in space and transposed in channels, padded by `kernel - 1 -
/// padding`. That form's matrix product has `cout * kh * kw` as its inner dimension (the
/// scatter form's is `cout`, 16 in the U-Net's first layers, which leaves the product bound
/// by writing a `cin * kh * kw`-row matrix that col2im then adds up), so it is used wherever
/// it applies.
pub fn backward_data(grad: &[f32], weight: &[f32], g: &ConvGeometry) -> Vec<f32> {
    if let Some((flipped, fg)) = g.input_gradient_as_convolution(weight) {
        return forward(grad, &flipped, None, &fg);
    }
    let (k, n) = (g.k(), g.n());
    assert_eq!(grad.len(), g.batch * g.output_len(), "gradient size");
    assert_eq!(weight.len(), g.cout * k, "weight size");
    let mut dx = super::zeroed(g.batch * g.input_len());
    if dx.is_empty() {
        return dx;
    }
    let wt = Mat::transposed(weight, k, g.cout);
    let intra = g.intra_image_threads();
    dx.par_chunks_mut(g.input_len())
        .zip(grad.par_chunks(g.output_len()))
        .for_each(|(dxb, gb)| {
            let gm = Mat::rows(gb, g.cout, n);
            if g.pointwise() {
                matmul(dxb, wt, gm, false, intra);
            } else {
                with_scratch(k * n, |dcols| {
                    matmul(dcols, wt, gm, false, intra);
                    col2im(dcols, g, dxb);
                });
            }
        });
    dx
}

/// Gradients with respect to the weight (`[cout, cin, kh, kw]`) and the bias (`[cout]`).
///
/// Computed as `dW^T = sum_b cols_b x G_b^T` with the output gradient transposed (it is the
/// small operand): the `gemm` crate is several times faster on this form than on
/// `G_b x cols_b^T` with its transposed view of the large im2col matrix.
pub fn backward_weight(x: &[f32], grad: &[f32], g: &ConvGeometry) -> (Vec<f32>, Vec<f32>) {
    let (k, n, cout) = (g.k(), g.n(), g.cout);
    assert_eq!(x.len(), g.batch * g.input_len(), "input size");
    assert_eq!(grad.len(), g.batch * g.output_len(), "gradient size");
    let zero = || (vec![0f32; k * cout], vec![0f32; cout]);
    if g.batch == 0 {
        return (vec![0f32; cout * k], vec![0f32; cout]);
    }
    let intra = g.intra_image_threads();
    if direct_conv::weight_grad_applies(g) {
        return direct_weight_gradient(x, grad, g, intra > 1);
    }
    if grouped_weight_grad::applies(g) {
        return grouped_weight_grad::backward_weight(x, grad, g);
    }
    // Per-sample partial sums in parallel, added in sample order: the result does not depend
    // on how the work was split between threads (a parallel fold's would).
    let parts: Vec<(Vec<f32>, Vec<f32>)> = x
        .par_chunks(g.input_len())
        .zip(grad.par_chunks(g.output_len()))
        .map(|(xb, gb)| {
            let (mut dwt, mut db) = zero();
            with_scratch(k * n, |cols| {
                let lhs = if g.pointwise() {
                    Mat::rows(xb, k, n)
                } else {
                    im2col(xb, g, cols);
                    Mat::rows(cols, k, n)
                };
                matmul(&mut dwt, lhs, Mat::transposed(gb, n, cout), false, intra);
            });
            for (d, row) in db.iter_mut().zip(gb.chunks_exact(n)) {
                *d = row.iter().sum::<f32>();
            }
            (dwt, db)
        })
        .collect();
    let (dwt, db) = parts.into_iter().fold(zero(), |(mut a, mut b), (c, d)| {
        a.iter_mut().zip(&c).for_each(|(x, y)| *x += y);
        b.iter_mut().zip(&d).for_each(|(x, y)| *x += y);
        (a, b)
    });
    let mut dw = vec![0f32; cout * k];
    for (kk, row) in dwt.chunks_exact(cout).enumerate() {
        for (co, v) in row.iter().enumerate() {
            dw[co * k + kk] = *v;
        }
    }
    (dw, db)
}

/// [`backward_weight`] by the direct kernels: per-image gradients in parallel, added in image
/// order (so the result does not depend on the split between threads).
fn direct_weight_gradient(
    x: &[f32],
    grad: &[f32],
    g: &ConvGeometry,
    parallel: bool,
) -> (Vec<f32>, Vec<f32>) {
    let (k, n, cout) = (g.k(), g.n(), g.cout);
    let parts: Vec<(Vec<f32>, Vec<f32>)> = x
        .par_chunks(g.input_len())
        .zip(grad.par_chunks(g.output_len()))
        .map(|(xb, gb)| {
            let mut dw = vec![0f32; cout * k];
            direct_conv::weight_grad_image(xb, gb, g, &mut dw, parallel);
            let db = gb
                .chunks_exact(n)
                .map(|row| row.iter().sum::<f32>())
                .collect();
            (dw, db)
        })
        .collect();
    let mut parts = parts.into_iter();
    let first = parts
        .next()
        .unwrap_or_else(|| (vec![0f32; cout * k], vec![0f32; cout]));
    parts.fold(first, |(mut a, mut b), (c, d)| {
        a.iter_mut().zip(&c).for_each(|(x, y)| *x += y);
        b.iter_mut().zip(&d).for_each(|(x, y)| *x += y);
        (a, b)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn noise(n: usize, seed: u32) -> Vec<f32> {
        (0..n)
            .map(|i| ((i as f32 + seed as f32 * 0.71) * 12.9898).sin() * 0.5)
            .collect()
    }

    /// Direct definition of the convolution.
    fn naive(x: &[f32], w: &[f32], b: &[f32], g: &ConvGeometry) -> Vec<f32> {
        let mut out = vec![0f32; g.batch * g.cout * g.n()];
        for bi in 0..g.batch {
            for co in 0..g.cout {
                for oy in 0..g.oh {
                    for ox in 0..g.ow {
                        let mut s = b[co];
                        for c in 0..g.cin {
                            for i in 0..g.kh {
                                for j in 0..g.kw {
                                    let iy = (oy * g.stride[0] + i * g.dilation[0]) as isize
                                        - g.padding[0] as isize;
                                    let ix = (ox * g.stride[1] + j * g.dilation[1]) as isize
                                        - g.padding[1] as isize;
                                    if iy >= 0
                                        && ix >= 0
                                        && (iy as usize) < g.h
                                        && (ix as usize) < g.w
                                    {
                                        s += x[((bi * g.cin + c) * g.h + iy as usize) * g.w
                                            + ix as usize]
                                            * w[((co * g.cin + c) * g.kh + i) * g.kw + j];
                                    }
                                }
                            }
                        }
                        out[((bi * g.cout + co) * g.oh + oy) * g.ow + ox] = s;
                    }
                }
            }
        }
        out
    }

    fn dot(a: &[f32], b: &[f32]) -> f64 {
        a.iter().zip(b).map(|(x, y)| *x as f64 * *y as f64).sum()
    }

    fn geometries() -> Vec<ConvGeometry> {
        let mk = |x, w, s, p, d| ConvGeometry::new(x, w, s, p, d).expect("geometry");
        vec![
            mk([2, 3, 9, 8], [4, 3, 3, 3], [1, 1], [1, 1], [1, 1]),
            mk([3, 4, 16, 12], [5, 4, 5, 5], [2, 2], [2, 2], [1, 1]),
            mk([2, 2, 7, 7], [3, 2, 3, 3], [2, 2], [1, 1], [1, 1]),
            mk([2, 6, 8, 8], [4, 6, 1, 1], [2, 2], [0, 0], [1, 1]),
            mk([2, 6, 5, 6], [4, 6, 1, 1], [1, 1], [0, 0], [1, 1]),
            mk([1, 2, 9, 9], [2, 2, 3, 3], [1, 2], [2, 1], [2, 1]),
            mk([1, 2, 8, 10], [3, 2, 3, 3], [3, 3], [1, 1], [1, 1]),
            // Batches of small maps: weight gradients from groups of images
            // (`grouped_weight_grad`; 4 groups of 2, then groups of 3, 3, 3 and 1).
            mk([8, 5, 8, 8], [6, 5, 3, 3], [1, 1], [1, 1], [1, 1]),
            mk([10, 3, 8, 6], [5, 3, 3, 3], [2, 2], [1, 1], [1, 1]),
            mk([3, 3, 20, 18], [4, 3, 3, 3], [2, 2], [1, 1], [1, 1]),
            // Stride 1: the input gradient as a convolution with the flipped weight.
            mk([2, 3, 8, 7], [4, 3, 3, 3], [1, 1], [0, 0], [1, 1]),
            mk([2, 2, 9, 8], [3, 2, 5, 5], [1, 1], [2, 2], [1, 1]),
            mk([1, 2, 6, 5], [2, 2, 3, 3], [1, 1], [2, 2], [1, 1]),
            mk([1, 2, 6, 7], [2, 2, 3, 1], [1, 1], [1, 0], [1, 1]),
            // Stride 1 with rows of 16+ columns: the direct kernels (forward, flipped-weight
            // input gradient; the weight gradient direct up to 32 input channels, im2col above).
            mk([2, 3, 6, 20], [5, 3, 3, 3], [1, 1], [1, 1], [1, 1]),
            mk([2, 40, 4, 16], [3, 40, 3, 3], [1, 1], [1, 1], [1, 1]),
            // One image with products over 8M multiply-adds: im2col, col2im and the matrix
            // products split over the pool.
            mk([1, 16, 48, 48], [32, 16, 3, 3], [1, 1], [1, 1], [1, 1]),
            mk([1, 16, 64, 64], [64, 16, 3, 3], [2, 2], [1, 1], [1, 1]),
        ]
    }

    #[test]
    fn forward_matches_the_definition() {
        for g in geometries() {
            let x = noise(g.batch * g.input_len(), 1);
            let w = noise(g.cout * g.k(), 2);
            let b = noise(g.cout, 3);
            let got = forward(&x, &w, Some(&b), &g);
            let want = naive(&x, &w, &b, &g);
            for (a, b) in got.iter().zip(&want) {
                assert!((a - b).abs() < 1e-4, "{g:?}: {a} vs {b}");
            }
        }
    }

    /// The gradients are the adjoints of the (bilinear) forward map:
    /// `<conv(x, w), g> = <x, dX(g)> = <w, dW(x, g)>`, and `<g, 1> = sum(dB)`.
    #[test]
    fn gradients_are_the_adjoints_of_the_forward_map() {
        for g in geometries() {
            let x = noise(g.batch * g.input_len(), 4);
            let w = noise(g.cout * g.k(), 5);
            let gr = noise(g.batch * g.output_len(), 6);
            let y = forward(&x, &w, None, &g);
            let lhs = dot(&y, &gr);
            let dx = backward_data(&gr, &w, &g);
            let (dw, db) = backward_weight(&x, &gr, &g);
            assert!(
                (lhs - dot(&x, &dx)).abs() < 1e-3 * lhs.abs().max(1.0),
                "{g:?}: data gradient"
            );
            assert!(
                (lhs - dot(&w, &dw)).abs() < 1e-3 * lhs.abs().max(1.0),
                "{g:?}: weight gradient"
            );
            let gsum: f64 = gr.iter().map(|v| *v as f64).sum();
            let dbsum: f64 = db.iter().map(|v| *v as f64).sum();
            assert!((gsum - dbsum).abs() < 1e-3);
        }
    }
}
