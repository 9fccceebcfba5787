//! Direct convolution for stride-1, undilated kernels up to 3 columns wide: the 3x3 layers of
//! the U-Net, LingUNet and the PVN2 feature net, and (through the flipped-weight form) their
//! input gradients.
//!
//! im2col copies every input pixel `kh * kw` times before a matrix product whose inner
//! dimension is only `cin * 9` (27-576 in aviary's networks); for these small channel counts
//! the copy and the narrow product tiles cost as much as the arithmetic. Here each image is
//! copied once into a zero-padded buffer and a register tile of 6 output channels x 16 output
//! columns accumulates over every input channel and kernel tap straight from it, as oneDNN's
//! direct convolutions do. The weight gradient is an implicit matrix product: per output pixel,
//! 16 output channels of the (transposed) output gradient meet broadcasts of the input at up
//! to 6 kernel taps, and the accumulators stay in registers over the whole image.
//!
//! The forward tile is plain Rust over fixed-size lane arrays; on x86-64 with AVX2 and FMA
//! (chosen at run time) it is compiled a second time for those features, where LLVM turns the
//! lane loops into vector fused multiply-adds. Builds with debug assertions (the test profile)
//! get an intrinsics tile instead: there LLVM does not vectorise the lane loops, and CI's
//! learning tests ran 1.8-2.6x slower with them. The weight gradient has its own AVX2
//! intrinsics (the portable form, 4 output channels x `kw` lane accumulators per input row,
//! is the fallback elsewhere).
#![allow(unsafe_code)]

use std::cell::RefCell;

use rayon::prelude::*;

use super::conv_geometry::ConvGeometry;

/// Lanes of one vector (an AVX2 register of `f32`).
const L: usize = 8;
/// Output channels per register tile of the forward kernel (6 x 2 vectors of accumulators).
const CB: usize = 6;
/// Output channels per register tile of the weight gradient (4 x `kw` vectors).
const WB: usize = 4;

/// Whether [`forward_image`] computes this convolution: stride 1, no dilation, a kernel 1-3
/// columns wide that is not 1x1 (pointwise convolutions are plain matrix products already),
/// rows of at least two vectors. At 4 columns half of every vector is padding and im2col with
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
/// [`forward_applies`], with at most 32 input channels. With more, the im2col matrix's rows
/// (`cin * kh * kw`) are enough for the `gemm` crate's product to be faster (measured at 48 and
/// 64 channels on 8-32 pixel rows).
pub(crate) fn weight_grad_applies(g: &ConvGeometry) -> bool {
    forward_applies(g) && g.cin <= 32
}

/// Output columns rounded up to whole vectors: the width of the padded output gradient rows.
fn vector_width(g: &ConvGeometry) -> usize {
    g.ow.div_ceil(L) * L
}

/// Row length of the padded input: wide enough that the last (partial) tile of a row and every
/// kernel tap stay inside it.
fn padded_width(g: &ConvGeometry) -> usize {
    vector_width(g) + g.kw - 1
}

/// Rows of the padded input.
fn padded_height(g: &ConvGeometry) -> usize {
    g.h + 2 * g.padding[0]
}

/// Output-channel blocks.
fn blocks(g: &ConvGeometry) -> usize {
    g.cout.div_ceil(CB)
}

/// The weight `[cout, cin, kh, kw]` re-laid as `[cout / 4, cin, kh, kw, 4]` (output channels
/// padded with zeros to a multiple of 4), so one tile's 4 weights of a tap are adjacent.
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

/// Multiply-add of the portable lane loops: fused where the target has the instruction (a
/// fused `mul_add` without it is a slow library call).
#[inline(always)]
fn mul_add(a: f32, b: f32, c: f32) -> f32 {
    if cfg!(any(target_feature = "fma", target_arch = "aarch64")) {
        a.mul_add(b, c)
    } else {
        a * b + c
    }
}

#[cfg(target_arch = "x86_64")]
fn has_avx2_fma() -> bool {
    std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
}

/// What one output-channel block's tiles need.
struct Block<'a> {
    g: &'a ConvGeometry,
    /// The padded image, `[cin, hp, wp]`.
    padded: &'a [f32],
    /// This block's packed weights, `[cin, kh, kw, 6]`.
    weights: &'a [f32],
    /// This block's biases (fewer than 6 in a last, partial block), or none.
    bias: Option<&'a [f32]>,
    /// Leaky-ReLU slope applied after the bias, if any.
    slope: Option<f32>,
    /// The output rows computed; the block's output buffer holds exactly these.
    rows: std::ops::Range<usize>,
}

/// One forward register tile: 6 output channels x `V` vectors at output row `oy`, column
/// `ox0`, accumulated over every input channel and kernel tap.
trait Tiles {
    fn tile<const V: usize>(b: &Block<'_>, oy: usize, ox0: usize) -> [[[f32; L]; V]; CB];
}

/// The tile in plain Rust lane loops; `FUSED`: with `f32::mul_add` (for code compiled with
/// FMA), else [`mul_add`].
struct Lanes<const FUSED: bool>;

impl<const FUSED: bool> Tiles for Lanes<FUSED> {
    #[inline(always)]
    fn tile<const V: usize>(b: &Block<'_>, oy: usize, ox0: usize) -> [[[f32; L]; V]; CB] {
        lane_tile::<FUSED, V>(b, oy, ox0)
    }
}

/// The tile in AVX2 intrinsics; only used once the CPU is known to have AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
struct Avx2;

#[cfg(target_arch = "x86_64")]
impl Tiles for Avx2 {
    #[inline(always)]
    fn tile<const V: usize>(b: &Block<'_>, oy: usize, ox0: usize) -> [[[f32; L]; V]; CB] {
        #[allow(unsafe_code)]
        // SAFETY: `Avx2` tiles run only inside `block_rows_avx2`, which is called only after
        // checking that the CPU has AVX2 and FMA.
        unsafe {
            avx2::tile(b, oy, ox0)
        }
    }
}

#[inline(always)]
fn lane_tile<const FUSED: bool, const V: usize>(
    b: &Block<'_>,
    oy: usize,
    ox0: usize,
) -> [[[f32; L]; V]; CB] {
    let g = b.g;
    let (hp, wp) = (padded_height(g), padded_width(g));
    let mut acc = [[[0f32; L]; V]; CB];
    for (ci, w_ci) in b.weights.chunks_exact(g.kh * g.kw * CB).enumerate() {
        let plane = &b.padded[ci * hp * wp..(ci + 1) * hp * wp];
        for (ky, w_row) in w_ci.chunks_exact(g.kw * CB).enumerate() {
            let row = &plane[(oy + ky) * wp + ox0..(oy + ky + 1) * wp];
            for (kx, w) in w_row.chunks_exact(CB).enumerate() {
                let mut xv = [[0f32; L]; V];
                for (v, x) in xv.iter_mut().enumerate() {
                    x.copy_from_slice(&row[kx + v * L..kx + (v + 1) * L]);
                }
                for (a, wv) in acc.iter_mut().zip(w) {
                    for (av, x) in a.iter_mut().zip(&xv) {
                        for (al, xl) in av.iter_mut().zip(x) {
                            *al = if FUSED {
                                xl.mul_add(*wv, *al)
                            } else {
                                mul_add(*xl, *wv, *al)
                            };
                        }
                    }
                }
            }
        }
    }
    acc
}

/// Writes a tile's valid columns into the block's output rows, with bias and activation.
#[inline(always)]
fn store<const V: usize>(
    b: &Block<'_>,
    acc: &[[[f32; L]; V]; CB],
    out: &mut [f32],
    oy: usize,
    ox0: usize,
) {
    let g = b.g;
    let n = b.rows.len() * g.ow;
    let at = (oy - b.rows.start) * g.ow + ox0;
    let cols = (g.ow - ox0).min(V * L);
    for (cb, (a, plane)) in acc.iter().zip(out.chunks_exact_mut(n)).enumerate() {
        let bias = b.bias.map_or(0.0, |bias| bias[cb]);
        let dst = &mut plane[at..at + cols];
        for (i, o) in dst.iter_mut().enumerate() {
            let t = a[i / L][i % L] + bias;
            *o = match b.slope {
                Some(s) if t < 0.0 => t * s,
                _ => t,
            };
        }
    }
}

/// The block's output rows: `out` holds its (up to 6) output channels' rows `b.rows`.
#[inline(always)]
fn block_rows<T: Tiles>(b: &Block<'_>, out: &mut [f32]) {
    let g = b.g;
    for oy in b.rows.clone() {
        let mut ox0 = 0;
        while ox0 < g.ow {
            // Tiles of 2 vectors (12 accumulators: 3 spilled registers), a row's odd last
            // vector alone.
            let v = (g.ow - ox0).div_ceil(L).min(2);
            if v == 2 {
                store(b, &T::tile::<2>(b, oy, ox0), out, oy, ox0);
            } else {
                store(b, &T::tile::<1>(b, oy, ox0), out, oy, ox0);
            }
            ox0 += v * L;
        }
    }
}

/// [`block_rows`] compiled for AVX2 and FMA. The caller checks that the CPU has them.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn block_rows_avx2<T: Tiles>(b: &Block<'_>, out: &mut [f32]) {
    block_rows::<T>(b, out);
}

fn run_block(b: &Block<'_>, out: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if has_avx2_fma() {
        #[allow(unsafe_code)]
        // SAFETY: the CPU has AVX2 and FMA, the features the function is compiled for.
        unsafe {
            // Optimised builds: the lane loops compiled for AVX2, which LLVM vectorises and
            // keeps in registers through the store (U-Net training 6-9% faster than the
            // intrinsics tile in release). With debug assertions (the test profile) it does
            // not vectorise them and the intrinsics tile is several times faster.
            if cfg!(debug_assertions) {
                block_rows_avx2::<Avx2>(b, out);
            } else {
                block_rows_avx2::<Lanes<true>>(b, out);
            }
        };
        return;
    }
    block_rows::<Lanes<false>>(b, out);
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
    forward_image_with(run_block, x, packed, bias, slope, g, out, parallel);
}

/// [`forward_image`] with each block's rows computed by `kernel`.
#[allow(clippy::too_many_arguments)]
fn forward_image_with(
    kernel: fn(&Block<'_>, &mut [f32]),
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
    let len = g.cin * padded_height(g) * padded_width(g);
    with_buffer(&PADDED, len, |padded| {
        pad_input(x, g, padded);
        #[cfg(target_arch = "x86_64")]
        if has_avx2_fma() {
            return avx2_weight_grad(padded, grad, g, dw, parallel);
        }
        portable_weight_grad(padded, grad, g, dw, parallel);
    });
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

/// Output channels per block of the AVX2 weight gradient (two vectors).
#[cfg(target_arch = "x86_64")]
const GB: usize = 2 * L;

/// [`weight_grad_image`] as an implicit matrix product, from the padded input: the output
/// gradient transposed to `[pixel, channel]` (channels padded to 16), so that per pixel two
/// vectors of 16 output channels meet broadcasts of the input at up to 6 kernel taps and the
/// 12 accumulators stay in registers over the whole image.
#[cfg(target_arch = "x86_64")]
fn avx2_weight_grad(
    padded: &[f32],
    grad: &[f32],
    g: &ConvGeometry,
    dw: &mut [f32],
    parallel: bool,
) {
    let n = g.n();
    let coutp = g.cout.div_ceil(GB) * GB;
    with_buffer(&PADDED_GRAD, n * coutp, |gt| {
        for (co, plane) in grad.chunks_exact(n).enumerate() {
            for (p, v) in plane.iter().enumerate() {
                gt[p * coutp + co] = *v;
            }
        }
        let gt = &*gt;
        let run = |(i, d): (usize, &mut [f32])| {
            #[allow(unsafe_code)]
            // SAFETY: the CPU has AVX2 and FMA (checked by the caller), the features the
            // function is compiled for.
            unsafe {
                avx2::weight_block(g, padded, gt, coutp, i * GB, d)
            };
        };
        for_each_chunk(dw, GB * g.k(), parallel, run);
    });
}

/// The weight-gradient loop in AVX2 intrinsics.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::{
        __m256, _mm256_fmadd_ps, _mm256_loadu_ps, _mm256_set1_ps, _mm256_setzero_ps,
        _mm256_storeu_ps,
    };

    use super::{Block, CB, ConvGeometry, GB, L, padded_height, padded_width};

    /// Loads 8 lanes from the front of `s`.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn load(s: &[f32]) -> __m256 {
        let s: &[f32; L] = s[..L].try_into().unwrap_or(&[0.0; L]);
        // SAFETY: `s` is 8 valid floats; unaligned loads are allowed.
        unsafe { _mm256_loadu_ps(s.as_ptr()) }
    }

    /// The forward tile of 6 output channels x `V` vectors at output row `oy`, column `ox0`
    /// (`super::lane_tile` in intrinsics, for builds with debug assertions, where LLVM does
    /// not vectorise the lane loops).
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    pub(super) fn tile<const V: usize>(
        b: &Block<'_>,
        oy: usize,
        ox0: usize,
    ) -> [[[f32; L]; V]; CB] {
        let g = b.g;
        let (hp, wp) = (padded_height(g), padded_width(g));
        let mut acc = [[_mm256_setzero_ps(); V]; CB];
        let mut xv = [_mm256_setzero_ps(); V];
        // The same iteration as the portable tile: exact chunks leave no bounds checks in the
        // tap loop.
        for (ci, w_ci) in b.weights.chunks_exact(g.kh * g.kw * CB).enumerate() {
            let plane = &b.padded[ci * hp * wp..(ci + 1) * hp * wp];
            for (ky, w_row) in w_ci.chunks_exact(g.kw * CB).enumerate() {
                let row = &plane[(oy + ky) * wp + ox0..(oy + ky + 1) * wp];
                for (kx, w) in w_row.chunks_exact(CB).enumerate() {
                    for (v, x) in xv.iter_mut().enumerate() {
                        *x = load(&row[kx + v * L..]);
                    }
                    // Index loops of constant length, as in `rows`.
                    for c in 0..CB {
                        let wb = _mm256_set1_ps(w[c]);
                        for v in 0..V {
                            acc[c][v] = _mm256_fmadd_ps(xv[v], wb, acc[c][v]);
                        }
                    }
                }
            }
        }
        let mut lanes = [[[0f32; L]; V]; CB];
        for (dst, a) in lanes.iter_mut().zip(&acc) {
            for (d, v) in dst.iter_mut().zip(a) {
                // SAFETY: `d` holds 8 floats.
                unsafe { _mm256_storeu_ps(d.as_mut_ptr(), *v) };
            }
        }
        lanes
    }

    /// The weight gradient of output channels `co0..co0 + 16` (`dw`: their rows, added to)
    /// for kernel rows `ky0..ky0 + R`, from the transposed output gradient `gt`
    /// (`[pixel, coutp]`).
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    fn rows<const R: usize, const KW: usize>(
        g: &ConvGeometry,
        plane: &[f32],
        gt: &[f32],
        coutp: usize,
        co0: usize,
        ci: usize,
        ky0: usize,
        dw: &mut [f32],
    ) {
        let wp = padded_width(g);
        let mut acc = [[[_mm256_setzero_ps(); 2]; KW]; R];
        for oy in 0..g.oh {
            let xrows: [&[f32]; R] =
                std::array::from_fn(|r| &plane[(oy + ky0 + r) * wp..(oy + ky0 + r + 1) * wp]);
            let grow = &gt[oy * g.ow * coutp..(oy + 1) * g.ow * coutp];
            for ox in 0..g.ow {
                let gp = &grow[ox * coutp + co0..];
                let gv = [load(gp), load(&gp[L..])];
                // Index loops of constant length: LLVM unrolls them and keeps `acc` in
                // registers (iterator chains over the slices left it in memory).
                for r in 0..R {
                    let xr: &[f32; KW] = xrows[r][ox..ox + KW].try_into().unwrap_or(&[0.0; KW]);
                    for kx in 0..KW {
                        let b = _mm256_set1_ps(xr[kx]);
                        acc[r][kx][0] = _mm256_fmadd_ps(b, gv[0], acc[r][kx][0]);
                        acc[r][kx][1] = _mm256_fmadd_ps(b, gv[1], acc[r][kx][1]);
                    }
                }
            }
        }
        let per_co = g.k();
        for (r, a) in acc.iter().enumerate() {
            for (kx, v) in a.iter().enumerate() {
                let mut lanes = [0f32; GB];
                // SAFETY: `lanes` holds 16 floats.
                unsafe {
                    _mm256_storeu_ps(lanes.as_mut_ptr(), v[0]);
                    _mm256_storeu_ps(lanes[L..].as_mut_ptr(), v[1]);
                }
                let tap = (ci * g.kh + ky0 + r) * g.kw + kx;
                for (c, l) in lanes.iter().enumerate() {
                    if let Some(d) = dw.get_mut(c * per_co + tap) {
                        *d += l;
                    }
                }
            }
        }
    }

    #[inline]
    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    fn rows_kw<const R: usize>(
        g: &ConvGeometry,
        plane: &[f32],
        gt: &[f32],
        coutp: usize,
        co0: usize,
        ci: usize,
        ky0: usize,
        dw: &mut [f32],
    ) {
        match g.kw {
            1 => rows::<R, 1>(g, plane, gt, coutp, co0, ci, ky0, dw),
            2 => rows::<R, 2>(g, plane, gt, coutp, co0, ci, ky0, dw),
            _ => rows::<R, 3>(g, plane, gt, coutp, co0, ci, ky0, dw),
        }
    }

    /// The weight gradient of output channels `co0..co0 + 16`: `dw` holds their rows
    /// (`[<= 16, cin, kh, kw]`), added to.
    #[target_feature(enable = "avx2,fma")]
    pub(super) fn weight_block(
        g: &ConvGeometry,
        padded: &[f32],
        gt: &[f32],
        coutp: usize,
        co0: usize,
        dw: &mut [f32],
    ) {
        let (hp, wp) = (padded_height(g), padded_width(g));
        for ci in 0..g.cin {
            let plane = &padded[ci * hp * wp..(ci + 1) * hp * wp];
            // Kernel rows two at a time (12 accumulators at kw = 3), an odd last one alone.
            let mut ky = 0;
            while ky + 2 <= g.kh {
                rows_kw::<2>(g, plane, gt, coutp, co0, ci, ky, dw);
                ky += 2;
            }
            if ky < g.kh {
                rows_kw::<1>(g, plane, gt, coutp, co0, ci, ky, dw);
            }
        }
    }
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

    #[cfg(target_arch = "x86_64")]
    fn avx2_lanes(b: &Block<'_>, out: &mut [f32]) {
        // SAFETY: pushed only where the CPU has AVX2 and FMA.
        unsafe { block_rows_avx2::<Lanes<true>>(b, out) }
    }

    #[cfg(target_arch = "x86_64")]
    fn avx2_intrinsics(b: &Block<'_>, out: &mut [f32]) {
        // SAFETY: pushed only where the CPU has AVX2 and FMA.
        unsafe { block_rows_avx2::<Avx2>(b, out) }
    }

    #[test]
    fn forward_matches_the_definition_with_bias_and_activation() {
        for g in geometries() {
            assert!(forward_applies(&g), "{g:?}");
            let x = noise(g.cin * g.h * g.w, 1);
            let w = noise(g.cout * g.k(), 2);
            let b = noise(g.cout, 3);
            let want = naive(&x, &w, &g);
            // Every tile: the portable lane loops, and on AVX2 machines both AVX2 forms
            // whichever the build dispatches to.
            let mut kernels: Vec<fn(&Block<'_>, &mut [f32])> = vec![block_rows::<Lanes<false>>];
            #[cfg(target_arch = "x86_64")]
            if has_avx2_fma() {
                kernels.push(avx2_lanes);
                kernels.push(avx2_intrinsics);
            }
            for (kernel, parallel, slope) in kernels
                .into_iter()
                .flat_map(|k| [(k, false, None), (k, true, Some(0.1))])
            {
                let mut out = vec![f32::NAN; g.cout * g.n()];
                forward_image_with(
                    kernel,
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
                    assert!((*got as f64 - t).abs() < 1e-5, "{g:?} at {i}: {got} vs {t}");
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
            for parallel in [false, true] {
                let mut dw = vec![0.5f32; g.cout * g.k()];
                weight_grad_image(&x, &gr, &g, &mut dw, parallel);
                for (i, got) in dw.iter().enumerate() {
                    let mut unit = vec![0f32; g.cout * g.k()];
                    unit[i] = 1.0;
                    let y = naive(&x, &unit, &g);
                    let want: f64 =
                        0.5 + y.iter().zip(&gr).map(|(a, b)| a * *b as f64).sum::<f64>();
                    assert!(
                        (*got as f64 - want).abs() < 1e-4,
                        "{g:?} at {i}: {got} vs {want}"
                    );
                }
            }
        }
    }
}
