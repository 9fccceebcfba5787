//! Weight gradients of convolutions on small maps (ResNet8's 8x8 and 4x4 residual blocks, the
//! deepest U-Net levels) from groups of images instead of single images.
//!
//! One image of such a layer gives a product whose inner dimension is its 16-64 output
//! pixels: the `gemm` crate then spends its time writing a `cin * kh * kw x cout` partial
//! gradient per image, which the calling thread allocates, zeroes and adds up afterwards.
//! Here a fixed number of images (so that a group has about [`GROUP_PIXELS`] pixels) share one
//! im2col matrix (`[k, images * n]`, one column block per image) and one product; the groups
//! run in parallel and their partial sums are added in group order. The grouping depends on
//! the geometry only, never on the number of threads, so the result is deterministic.
//!
//! Measured and not kept: the same batching for the forward pass and the input gradient, as
//! one product over the whole batch split by `gemm` itself (ResNet8's 8x8 layers 1.6-2x
//! slower than one product per image on each core, which already runs near the core's peak).

use std::cell::RefCell;

use rayon::prelude::*;

use super::conv_geometry::ConvGeometry;
use super::gemm::{Mat, matmul};
use super::im2col::{im2col_channel, split_phases, with_phase_scratch};

/// Output pixels a group of images aims for (the inner dimension of its product).
const GROUP_PIXELS: usize = 256;

thread_local! {
    static COLS: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// Images per group for this geometry (at least 2 where the path applies): about
/// [`GROUP_PIXELS`] pixels, and at most a quarter of the batch so that the groups still
/// spread over the pool (one group per core measured slower on the 4x4 layers).
fn group_images(g: &ConvGeometry) -> usize {
    (GROUP_PIXELS / g.n().max(1))
        .min(g.batch.div_ceil(4))
        .max(1)
}

/// Whether [`backward_weight`] computes this convolution's weight gradient: several images
/// whose maps are small enough that at least two share a group.
pub(super) fn applies(g: &ConvGeometry) -> bool {
    g.batch > 1 && g.n() > 0 && group_images(g) > 1 && g.k() > 0 && g.cout > 0
}

/// Runs `f` on a buffer of `len` floats: this thread's reused one, or a fresh one if that is
/// in use further up this thread's stack.
fn with_cols<R>(len: usize, f: impl FnOnce(&mut [f32]) -> R) -> R {
    COLS.with(|cell| match cell.try_borrow_mut() {
        Ok(mut buf) => {
            if buf.len() < len {
                buf.resize(len, 0.0);
            }
            f(&mut buf[..len])
        }
        Err(_) => f(&mut vec![0f32; len]),
    })
}

/// Fills `cols` (`[k, images * n]`) from `images` consecutive images `x`: input channel `c`'s
/// `kh * kw` rows, image `b` in columns `b * n .. (b + 1) * n`.
fn im2col_images(x: &[f32], g: &ConvGeometry, images: usize, cols: &mut [f32]) {
    let (n, ld) = (g.n(), images * g.n());
    let taps = g.kh * g.kw;
    let plane = g.h * g.w;
    let [_, sx] = g.stride;
    let pw = g.w.div_ceil(sx);
    for (c, rows) in cols.chunks_exact_mut(taps * ld).enumerate() {
        for b in 0..images {
            let xc = &x[(b * g.cin + c) * plane..][..plane];
            let dst = &mut rows[b * n..];
            if sx == 1 {
                im2col_channel(xc, g, dst, g.w, 1, ld);
            } else {
                with_phase_scratch(g.h * sx * pw, |phases| {
                    for (row, out) in xc.chunks_exact(g.w).zip(phases.chunks_exact_mut(sx * pw)) {
                        split_phases(row, out, sx, pw);
                    }
                    im2col_channel(phases, g, dst, pw, sx, ld);
                });
            }
        }
    }
}

/// Weight (`[cout, cin, kh, kw]`) and bias (`[cout]`) gradients as
/// [`super::conv::backward_weight`]: per group, `dW^T += cols x G^T` with the inner dimension
/// over the group's pixels.
pub(super) fn backward_weight(x: &[f32], grad: &[f32], g: &ConvGeometry) -> (Vec<f32>, Vec<f32>) {
    let (k, n, cout) = (g.k(), g.n(), g.cout);
    let images = group_images(g);
    let parts: Vec<(Vec<f32>, Vec<f32>)> = x
        .par_chunks(images * g.input_len())
        .zip(grad.par_chunks(images * g.output_len()))
        .map(|(xg, gg)| {
            let count = gg.len() / g.output_len();
            let ld = count * n;
            // The group's output gradient channel-major: `[cout, count * n]`.
            let mut gcm = vec![0f32; cout * ld];
            for (co, row) in gcm.chunks_exact_mut(ld).enumerate() {
                for (b, dst) in row.chunks_exact_mut(n).enumerate() {
                    dst.copy_from_slice(&gg[(b * cout + co) * n..][..n]);
                }
            }
            let mut dwt = vec![0f32; k * cout];
            with_cols(k * ld, |cols| {
                im2col_images(xg, g, count, cols);
                matmul(
                    &mut dwt,
                    Mat::rows(cols, k, ld),
                    Mat::transposed(&gcm, ld, cout),
                    false,
                    1,
                );
            });
            let db = gcm
                .chunks_exact(ld)
                .map(|r| r.iter().sum::<f32>())
                .collect();
            (dwt, db)
        })
        .collect();
    let mut parts = parts.into_iter();
    let (mut dwt, mut db) = parts
        .next()
        .unwrap_or_else(|| (vec![0f32; k * cout], vec![0f32; cout]));
    for (c, d) in parts {
        dwt.iter_mut().zip(&c).for_each(|(a, b)| *a += b);
        db.iter_mut().zip(&d).for_each(|(a, b)| *a += b);
    }
    let mut dw = vec![0f32; cout * k];
    for (kk, row) in dwt.chunks_exact(cout).enumerate() {
        for (co, v) in row.iter().enumerate() {
            dw[co * k + kk] = *v;
        }
    }
    (dw, db)
}
