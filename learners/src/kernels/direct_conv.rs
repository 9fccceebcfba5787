//! Direct convolution for stride-1, undilated kernels up to 3 columns wide: the 3x3 layers of
//! the U-Net, LingUNet and the PVN2 feature net, and (through the flipped-weight form) their
//! input gradients.
//!
//! im2col copies every input pixel `kh * kw` times before a matrix product whose inner
//! dimension is only `cin * 9` (27-576 in aviary's networks); for these small channel counts
//! the copy and the narrow product tiles cost as much as the arithmetic. Here each image is
//! copied once into a zero-padded buffer and a register tile of 6 output channels x 2 vectors
//! of output columns accumulates over every input channel and kernel tap straight from it, as
//! oneDNN's direct convolutions do. The weight gradient is an implicit matrix product: per
//! output pixel, a vector or two of output channels of the (transposed) output gradient meet
//! broadcasts of the input at several kernel taps, and the accumulators stay in registers over
//! the whole image.
//!
//! Three paths, chosen at run time ([`super::simd_level`]): AVX-512 (16 lanes) and AVX2 + FMA
//! (8 lanes) by intrinsics written once for both vector widths (`simd.rs`), and plain Rust lane
//! loops elsewhere. On AVX2 the forward tile of optimised builds is the lane loops compiled
//! for AVX2, which LLVM vectorises and keeps in registers through the store (U-Net training
//! 6-9% faster than the intrinsics tile); builds with debug assertions (the test profile) take
//! the intrinsics, where LLVM does not vectorise the lane loops (CI's learning tests ran
//! 1.8-2.6x slower with them).
#![allow(unsafe_code)]

mod simd;
mod tile;

use std::cell::RefCell;

use rayon::prelude::*;

use super::conv_geometry::ConvGeometry;
use super::simd_level::{self, SimdLevel};
use tile::{Block, CB, L, Lanes, block_rows, mul_add, padded_height, padded_width};

/// Output channels per register tile of the portable weight gradient (4 x `kw` vectors).
const WB: usize = 4;

/// Whether [`forward_image`] computes this convolution: stride 1, no dilation, a kernel 1-3
/// columns wide that is not 1x1 (pointwise convolutions are plain matrix products already),
/// rows of at least 16 columns. At 4 columns half of every vector is padding and im2col with
/// the matrix product measured twice as fast; at 8 the two were even alone, and ResNet8 64x64
/// (whose 3x3 stride-1 layers are 8x8 and 4x4) trained 10% slower with the direct kernels
/// (0.99 of PyTorch against 1.11, 5 and 3 alternating rounds, same session).
pub(crate) fn forward_applies(g: &ConvGeometry) -> bool {
    g.stride == [1, 1]
        && g.dilation == [1, 1]
        && (1..=3).contains(&g.kw)
        && !(g.kh == 1 && g.kw == 1)
        && g.ow >= 2 * L
        && g.oh > 0
}

/// Whether [`weight_grad_image`] computes this convolution's weight gradient: as
/// [`forward_applies`], with at most [`weight_grad_max_cin`] input channels.
pub(crate) fn weight_grad_applies(g: &ConvGeometry) -> bool {
    forward_applies(g) && g.cin <= weight_grad_max_cin(simd_level::active())
}

/// The most input channels for which the direct weight gradient beats im2col and the `gemm`
/// crate's product on path `level`: with more, the im2col matrix's rows (`cin * kh * kw`) are
/// enough for the product. On AVX2 that is from 48 channels (measured at 48 and 64 on 8-32
/// pixel rows); on AVX-512 the direct form still wins at LingUNet's 48 (its training 126 ->
/// 166 maps/s, PVN2 Stage 1 33.3 -> 37.1 frames/s, 3 alternating rounds, Zen 5).
fn weight_grad_max_cin(level: SimdLevel) -> usize {
    match level {
        SimdLevel::Avx512 => 64,
        _ => 32,
    }
}

/// Output columns rounded up to whole portable vectors: the width of the portable weight
/// gradient's padded output-gradient rows.
fn vector_width(g: &ConvGeometry) -> usize {
    g.ow.div_ceil(L) * L
}

/// Output-channel blocks.
fn blocks(g: &ConvGeometry) -> usize {
    g.cout.div_ceil(CB)
}

/// The weight `[cout, cin, kh, kw]` re-laid as `[cout / 6, cin, kh, kw, 6]` (output channels
/// padded with zeros to a multiple of 6), so one tile's 6 weights of a tap are adjacent.
pub(crate) fn pack_weight(weight: &[f32], g: &ConvGeometry) -> Vec<f32> {
    let taps = g.k();
    let mut packed = vec![0f32; blocks(g) * taps * CB];
    for (co, w) in weight.chunks_exact(taps).enumerate().take(g.cout) {
        let block = &mut packed[(co / CB) * taps * CB..][..taps * CB];
        for (t, v) in w.iter().enumerate() {
            block[t * CB + co % CB] = *v;
        }
    }
    packed
}

thread_local! {
    static PADDED: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
    static PADDED_GRAD: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// Runs `f` on a zeroed buffer of `len` floats: this thread's reusable one, or a fresh one if
/// that is in use (a rayon thread waiting inside a nested parallel loop may start another
/// image's work).
fn with_buffer<R>(
    key: &'static std::thread::LocalKey<RefCell<Vec<f32>>>,
    len: usize,
    f: impl FnOnce(&mut [f32]) -> R,
) -> R {
    key.with(|cell| match cell.try_borrow_mut() {
        Ok(mut buf) => {
            buf.clear();
            buf.resize(len, 0.0);
            f(&mut buf[..])
        }
        Err(_) => f(&mut vec![0f32; len]),
    })
}

/// Copies one image `[cin, h, w]` into `padded` (`[cin, hp, wp]`, zeroed) at offset
/// `(padding_y, padding_x)`.
fn pad_input(x: &[f32], g: &ConvGeometry, padded: &mut [f32]) {
    let (hp, wp) = (padded_height(g), padded_width(g));
    let [py, px] = g.padding;
    for (plane, dst) in x
        .chunks_exact(g.h * g.w)
        .zip(padded.chunks_exact_mut(hp * wp))
    {
        for (row, out) in plane.chunks_exact(g.w).zip(dst[py * wp..].chunks_mut(wp)) {
            out[px..px + g.w].copy_from_slice(row);
        }
    }
}

/// One block's rows by the path this process runs ([`simd_level::active`]).
fn run_block(b: &Block<'_>, out: &mut [f32]) {
    run_block_on(simd_level::active(), b, out);
}

/// One block's rows by the path `level`, which the CPU must have (the callers pass
/// [`simd_level::active`], or in tests a level at or below [`simd_level::detected`]).
fn run_block_on(level: SimdLevel, b: &Block<'_>, out: &mut [f32]) {
    match level {
        #[cfg(target_arch = "x86_64")]
        #[allow(unsafe_code)]
        // SAFETY: the CPU has AVX-512F, the feature the function is compiled for.
        SimdLevel::Avx512 => unsafe { simd::avx512::block_rows::<simd::avx512::Tile>(b, out) },
        #[cfg(target_arch = "x86_64")]
        #[allow(unsafe_code)]
        // SAFETY: the CPU has AVX2 and FMA, the features the function is compiled for.
        SimdLevel::Avx2 => unsafe {
            if cfg!(debug_assertions) {
                simd::avx2::block_rows::<simd::avx2::Tile>(b, out);
            } else {
                simd::avx2::block_rows::<Lanes<true>>(b, out);
            }
        },
        _ => block_rows::<L, Lanes<false>>(b, out),
    }
}

/// One image's `leaky_relu(conv(x, weight) + bias)` (`slope` none: no activation) into `out`
/// (`[cout, oh, ow]`, every element written), with the weight from [`pack_weight`]. With
/// `parallel` the output-channel blocks are spread over the rayon pool (one image alone).
pub(crate) fn forward_image(
    x: &[f32],
    packed: &[f32],
    bias: Option<&[f32]>,
    slope: Option<f32>,
    g: &ConvGeometry,
    out: &mut [f32],
    parallel: bool,
) {
    forward_image_with(&run_block, x, packed, bias, slope, g, out, parallel);
}

/// [`forward_image`] with each block's rows computed by `kernel`.
#[allow(clippy::too_many_arguments)]
fn forward_image_with(
    kernel: &(dyn Fn(&Block<'_>, &mut [f32]) + Sync),
    x: &[f32],
    packed: &[f32],
    bias: Option<&[f32]>,
    slope: Option<f32>,
    g: &ConvGeometry,
    out: &mut [f32],
    parallel: bool,
) {
    let len = g.cin * padded_height(g) * padded_width(g);
    let taps = g.k() * CB;
    with_buffer(&PADDED, len, |padded| {
        pad_input(x, g, padded);
        let padded = &*padded;
        let block = |i: usize, rows: std::ops::Range<usize>| Block {
            g,
            padded,
            weights: &packed[i * taps..(i + 1) * taps],
            bias: bias.map(|b| &b[i * CB..((i + 1) * CB).min(g.cout)]),
            slope,
            rows,
        };
        let chunks = CB * g.n();
        let threads = rayon::current_num_threads();
        if !parallel || blocks(g) >= 2 * threads {
            for_each_chunk(out, chunks, parallel, |(i, o)| {
                kernel(&block(i, 0..g.oh), o)
            });
        } else {
            // Too few channel blocks to share evenly (16 channels are 3 blocks): each thread
            // takes a band of rows of every block into its own buffer, copied out after.
            let bands: Vec<(std::ops::Range<usize>, Vec<f32>)> = (0..threads)
                .into_par_iter()
                .map(|t| {
                    let rows = g.oh * t / threads..g.oh * (t + 1) / threads;
                    if rows.is_empty() {
                        return (rows, Vec::new());
                    }
                    let mut band = vec![0f32; g.cout * rows.len() * g.ow];
                    for (i, o) in band.chunks_mut(CB * rows.len() * g.ow).enumerate() {
                        kernel(&block(i, rows.clone()), o);
                    }
                    (rows, band)
                })
                .collect();
            for (rows, band) in bands {
                let len = rows.len() * g.ow;
                for (plane, src) in out
                    .chunks_exact_mut(g.n())
                    .zip(band.chunks_exact(len.max(1)))
                {
                    plane[rows.start * g.ow..rows.end * g.ow].copy_from_slice(&src[..len]);
                }
            }
        }
    });
}

/// Runs `run` on every `chunk`-long piece of `data` with its index: over the rayon pool with
/// `parallel`, else in order on this thread.
fn for_each_chunk(
    data: &mut [f32],
    chunk: usize,
    parallel: bool,
    run: impl Fn((usize, &mut [f32])) + Send + Sync,
) {
    if parallel {
        data.par_chunks_mut(chunk).enumerate().for_each(run);
    } else {
        data.chunks_mut(chunk).enumerate().for_each(run);
    }
}

/// The portable weight gradient of one block: 4 output channels' rows of `dw`
/// (`[4, cin, kh, kw]`), added to.
#[inline(always)]
fn weight_block<const KW: usize>(
    g: &ConvGeometry,
    padded: &[f32],
    grad_rows: &[f32],
    dw: &mut [f32],
) {
    let (hp, wp, owp) = (padded_height(g), padded_width(g), vector_width(g));
    let gplane = g.oh * owp;
    let per_co = g.k();
    for ci in 0..g.cin {
        let plane = &padded[ci * hp * wp..(ci + 1) * hp * wp];
        for ky in 0..g.kh {
            let mut acc = [[[0f32; L]; KW]; WB];
            for oy in 0..g.oh {
                let row = &plane[(oy + ky) * wp..(oy + ky + 1) * wp];
                for t in 0..owp / L {
                    let mut xv = [[0f32; L]; KW];
                    for (kx, v) in xv.iter_mut().enumerate() {
                        v.copy_from_slice(&row[t * L + kx..t * L + kx + L]);
                    }
                    // One output-gradient vector at a time: 4 x 3 accumulators, 3 input
                    // vectors and it fill the 16 AVX2 registers.
                    for (cb, a) in acc.iter_mut().enumerate() {
                        let at = cb * gplane + oy * owp + t * L;
                        let mut gr = [0f32; L];
                        gr.copy_from_slice(&grad_rows[at..at + L]);
                        for (ak, x) in a.iter_mut().zip(&xv) {
                            for ((al, gl), xl) in ak.iter_mut().zip(&gr).zip(x) {
                                *al = mul_add(*gl, *xl, *al);
                            }
                        }
                    }
                }
            }
            for (cb, a) in acc.iter().enumerate() {
                let Some(dst) = dw.get_mut(cb * per_co..(cb + 1) * per_co) else {
                    break;
                };
                for (kx, v) in a.iter().enumerate() {
                    dst[(ci * g.kh + ky) * g.kw + kx] += v.iter().sum::<f32>();
                }
            }
        }
    }
}

#[inline(always)]
fn weight_block_any(g: &ConvGeometry, padded: &[f32], grad: &[f32], dw: &mut [f32]) {
    match g.kw {
        1 => weight_block::<1>(g, padded, grad, dw),
        2 => weight_block::<2>(g, padded, grad, dw),
        _ => weight_block::<3>(g, padded, grad, dw),
    }
}

/// Adds one image's weight gradient (`[cout, cin, kh, kw]`) to `dw`, from its input `x`
/// (`[cin, h, w]`) and output gradient `grad` (`[cout, oh, ow]`). With `parallel` the
/// output-channel blocks are spread over the rayon pool.
pub(crate) fn weight_grad_image(
    x: &[f32],
    grad: &[f32],
    g: &ConvGeometry,
    dw: &mut [f32],
    parallel: bool,
) {
    weight_grad_image_on(simd_level::active(), x, grad, g, dw, parallel);
}

/// [`weight_grad_image`] by the path `level`, which the CPU must have.
fn weight_grad_image_on(
    level: SimdLevel,
    x: &[f32],
    grad: &[f32],
    g: &ConvGeometry,
    dw: &mut [f32],
    parallel: bool,
) {
    let len = g.cin * padded_height(g) * padded_width(g);
    with_buffer(&PADDED, len, |padded| {
        pad_input(x, g, padded);
        #[cfg(target_arch = "x86_64")]
        if let Some((gb, block)) = simd_weight_block(level) {
            let run = |gt: &[f32], coutp, co0, d: &mut [f32]| {
                #[allow(unsafe_code)]
                // SAFETY: `level` is a path the CPU has (the caller's contract), and
                // `simd_weight_block` gave the block compiled for that path's features.
                unsafe {
                    block(g, padded, gt, coutp, co0, d)
                }
            };
            return transposed_weight_grad(gb, run, grad, g, dw, parallel);
        }
        #[cfg(not(target_arch = "x86_64"))]
        let _ = level;
        portable_weight_grad(padded, grad, g, dw, parallel);
    });
}

/// One intrinsics path's weight-gradient block: `(geometry, padded input, transposed output
/// gradient, its padded channel count, first output channel, the block's rows of dw)`.
#[cfg(target_arch = "x86_64")]
type WeightBlock = unsafe fn(&ConvGeometry, &[f32], &[f32], usize, usize, &mut [f32]);

/// The output channels per block and the weight-gradient block of path `level`, or `None`
/// for the portable loop.
#[cfg(target_arch = "x86_64")]
fn simd_weight_block(level: SimdLevel) -> Option<(usize, WeightBlock)> {
    match level {
        SimdLevel::Avx512 => Some((simd::avx512::GB, simd::avx512::weight_block)),
        SimdLevel::Avx2 => Some((simd::avx2::GB, simd::avx2::weight_block)),
        SimdLevel::Portable => None,
    }
}

/// [`weight_grad_image`] by the portable loop, from the padded input.
fn portable_weight_grad(
    padded: &[f32],
    grad: &[f32],
    g: &ConvGeometry,
    dw: &mut [f32],
    parallel: bool,
) {
    let owp = vector_width(g);
    let gplane = g.oh * owp;
    // The output gradient with rows padded to whole vectors and channels to whole blocks,
    // zeros beyond: the padding lanes add nothing.
    with_buffer(&PADDED_GRAD, g.cout.div_ceil(WB) * WB * gplane, |gp| {
        for (src, dst) in grad.chunks_exact(g.n()).zip(gp.chunks_exact_mut(gplane)) {
            for (s, d) in src.chunks_exact(g.ow).zip(dst.chunks_exact_mut(owp)) {
                d[..g.ow].copy_from_slice(s);
            }
        }
        let gp = &*gp;
        let run = |(i, d): (usize, &mut [f32])| {
            weight_block_any(g, padded, &gp[i * WB * gplane..(i + 1) * WB * gplane], d);
        };
        for_each_chunk(dw, WB * g.k(), parallel, run);
    });
}

/// [`weight_grad_image`] as an implicit matrix product: the output gradient transposed to
/// `[pixel, channel]` (channels padded to a multiple of `gb`), so that per pixel the vectors
/// of `gb` output channels meet broadcasts of the input at several kernel taps and the
/// accumulators stay in registers over the whole image. `block(gt, coutp, co0, dw)` adds
/// output channels `co0..co0 + gb` (their rows of `dw`) from the transposed gradient `gt`.
fn transposed_weight_grad(
    gb: usize,
    block: impl Fn(&[f32], usize, usize, &mut [f32]) + Sync,
    grad: &[f32],
    g: &ConvGeometry,
    dw: &mut [f32],
    parallel: bool,
) {
    let n = g.n();
    let coutp = g.cout.div_ceil(gb) * gb;
    with_buffer(&PADDED_GRAD, n * coutp, |gt| {
        for (co, plane) in grad.chunks_exact(n).enumerate() {
            for (p, v) in plane.iter().enumerate() {
                gt[p * coutp + co] = *v;
            }
        }
        let gt = &*gt;
        let run = |(i, d): (usize, &mut [f32])| block(gt, coutp, i * gb, d);
        for_each_chunk(dw, gb * g.k(), parallel, run);
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    fn noise(n: usize, seed: u32) -> Vec<f32> {
        (0..n)
            .map(|i| ((i as f32 + seed as f32 * 0.37) * 78.233).sin() * 0.5)
            .collect()
    }

    /// The textbook definition, in f64.
    fn naive(x: &[f32], w: &[f32], g: &ConvGeometry) -> Vec<f64> {
        let mut out = vec![0f64; g.cout * g.n()];
        for co in 0..g.cout {
            for oy in 0..g.oh {
                for ox in 0..g.ow {
                    let mut s = 0f64;
                    for ci in 0..g.cin {
                        for ky in 0..g.kh {
                            for kx in 0..g.kw {
                                let iy = (oy + ky) as isize - g.padding[0] as isize;
                                let ix = (ox + kx) as isize - g.padding[1] as isize;
                                if iy < 0 || ix < 0 || iy >= g.h as isize || ix >= g.w as isize {
                                    continue;
                                }
                                s += x[(ci * g.h + iy as usize) * g.w + ix as usize] as f64
                                    * w[((co * g.cin + ci) * g.kh + ky) * g.kw + kx] as f64;
                            }
                        }
                    }
                    out[(co * g.oh + oy) * g.ow + ox] = s;
                }
            }
        }
        out
    }

    fn geometries() -> Vec<ConvGeometry> {
        let mk = |x, w, p| ConvGeometry::new(x, w, [1, 1], p, [1, 1]).expect("geometry");
        vec![
            // Rows of 64 (4 tiles of 2 vectors), 5 output channels (a partial block).
            mk([1, 3, 5, 64], [5, 3, 3, 3], [1, 1]),
            // Rows that end in a partial vector, no padding, a 2-column kernel.
            mk([1, 2, 6, 21], [4, 2, 2, 2], [0, 0]),
            mk([1, 4, 7, 30], [8, 4, 3, 1], [1, 0]),
            mk([1, 3, 6, 14], [2, 3, 3, 3], [2, 2]),
            mk([1, 6, 9, 17], [9, 6, 5, 3], [2, 1]),
        ]
    }

    /// Every path this CPU runs, narrowest first.
    fn levels() -> Vec<SimdLevel> {
        [SimdLevel::Portable, SimdLevel::Avx2, SimdLevel::Avx512]
            .into_iter()
            .filter(|l| *l <= simd_level::detected())
            .collect()
    }

    /// A named way of computing one block's rows.
    type BlockKernel = Box<dyn Fn(&Block<'_>, &mut [f32]) + Sync>;

    /// Every forward tile this CPU runs: each path's, and on AVX2 both forms whichever the
    /// build dispatches to.
    fn forward_kernels() -> Vec<(&'static str, BlockKernel)> {
        let mut kernels: Vec<(&'static str, BlockKernel)> = Vec::new();
        for level in levels() {
            kernels.push((
                level.name(),
                Box::new(move |b, o| run_block_on(level, b, o)),
            ));
        }
        #[cfg(target_arch = "x86_64")]
        if simd_level::detected() >= SimdLevel::Avx2 {
            // SAFETY (both): pushed only where the CPU has AVX2 and FMA.
            kernels.push((
                "avx2 lanes",
                Box::new(|b, o| unsafe { simd::avx2::block_rows::<Lanes<true>>(b, o) }),
            ));
            kernels.push((
                "avx2 intrinsics",
                Box::new(|b, o| unsafe { simd::avx2::block_rows::<simd::avx2::Tile>(b, o) }),
            ));
        }
        kernels
    }

    #[test]
    fn forward_matches_the_definition_with_bias_and_activation() {
        for g in geometries() {
            assert!(forward_applies(&g), "{g:?}");
            let x = noise(g.cin * g.h * g.w, 1);
            let w = noise(g.cout * g.k(), 2);
            let b = noise(g.cout, 3);
            let want = naive(&x, &w, &g);
            let kernels = forward_kernels();
            for ((name, kernel), (parallel, slope)) in kernels
                .iter()
                .flat_map(|k| [(k, (false, None)), (k, (true, Some(0.1)))])
            {
                let mut out = vec![f32::NAN; g.cout * g.n()];
                forward_image_with(
                    kernel.as_ref(),
                    &x,
                    &pack_weight(&w, &g),
                    Some(&b),
                    slope,
                    &g,
                    &mut out,
                    parallel,
                );
                for (i, (got, want)) in out.iter().zip(&want).enumerate() {
                    let t = want + b[i / g.n()] as f64;
                    let t = match slope {
                        Some(s) if t < 0.0 => t * s as f64,
                        _ => t,
                    };
                    assert!(
                        (*got as f64 - t).abs() < 1e-5,
                        "{name} {g:?} at {i}: {got} vs {t}"
                    );
                }
            }
        }
    }

    /// `<conv(x, w), G> = <w, dW(x, G)>` for every weight: the weight gradient is exact when
    /// checked one weight at a time against the forward map's definition.
    #[test]
    fn weight_gradient_matches_the_definition() {
        for g in geometries() {
            let x = noise(g.cin * g.h * g.w, 4);
            let gr = noise(g.cout * g.n(), 5);
            for (level, parallel) in levels().into_iter().flat_map(|l| [(l, false), (l, true)]) {
                let mut dw = vec![0.5f32; g.cout * g.k()];
                weight_grad_image_on(level, &x, &gr, &g, &mut dw, parallel);
                for (i, got) in dw.iter().enumerate() {
                    let mut unit = vec![0f32; g.cout * g.k()];
                    unit[i] = 1.0;
                    let y = naive(&x, &unit, &g);
                    let want: f64 =
                        0.5 + y.iter().zip(&gr).map(|(a, b)| a * *b as f64).sum::<f64>();
                    assert!(
                        (*got as f64 - want).abs() < 1e-4,
                        "{} {g:?} at {i}: {got} vs {want}",
                        level.name()
                    );
                }
            }
        }
    }
}
