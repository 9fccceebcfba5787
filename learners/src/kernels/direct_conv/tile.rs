//! The forward register tile of the direct convolution, shared by every path: what a block
//! of output channels needs ([`Block`]), the tile interface ([`Tiles`]), the tile in plain
//! Rust lane loops, and the loop over a block's rows that stores tiles with bias and
//! activation. The padded input's layout is set here, so that every path reads the same
//! buffer.

use super::super::conv_geometry::ConvGeometry;

/// Lanes of the portable tile and of an AVX2 register of `f32`.
pub(super) const L: usize = 8;
/// Lanes of the widest vector any path uses (AVX-512): padded rows are whole multiples of it,
/// so every path's last tile of a row stays inside them.
pub(super) const WIDEST: usize = 16;
/// Output channels per register tile of the forward kernel (6 x 2 vectors of accumulators).
pub(super) const CB: usize = 6;
/// Row length of the padded input: wide enough that the last (partial) tile of a row and every
/// kernel tap stay inside it, on every path.
pub(super) fn padded_width(g: &ConvGeometry) -> usize {
    g.ow.div_ceil(WIDEST) * WIDEST + g.kw - 1
}

/// Rows of the padded input.
pub(super) fn padded_height(g: &ConvGeometry) -> usize {
    g.h + 2 * g.padding[0]
}

/// Multiply-add of the portable lane loops: fused where the target has the instruction (a
/// fused `mul_add` without it is a slow library call).
#[inline(always)]
pub(super) fn mul_add(a: f32, b: f32, c: f32) -> f32 {
    if cfg!(any(target_feature = "fma", target_arch = "aarch64")) {
        a.mul_add(b, c)
    } else {
        a * b + c
    }
}

/// What one output-channel block's tiles need.
pub(super) struct Block<'a> {
    pub(super) g: &'a ConvGeometry,
    /// The padded image, `[cin, hp, wp]`.
    pub(super) padded: &'a [f32],
    /// This block's packed weights, `[cin, kh, kw, 6]`.
    pub(super) weights: &'a [f32],
    /// This block's biases (fewer than 6 in a last, partial block), or none.
    pub(super) bias: Option<&'a [f32]>,
    /// Leaky-ReLU slope applied after the bias, if any.
    pub(super) slope: Option<f32>,
    /// The output rows computed; the block's output buffer holds exactly these.
    pub(super) rows: std::ops::Range<usize>,
}

/// One forward register tile of `L`-lane vectors: 6 output channels x `V` vectors at output
/// row `oy`, column `ox0`, accumulated over every input channel and kernel tap.
pub(super) trait Tiles<const L: usize> {
    fn tile<const V: usize>(b: &Block<'_>, oy: usize, ox0: usize) -> [[[f32; L]; V]; CB];
}

/// The tile in plain Rust lane loops; `FUSED`: with `f32::mul_add` (for code compiled with
/// FMA), else [`mul_add`].
pub(super) struct Lanes<const FUSED: bool>;

impl<const FUSED: bool, const L: usize> Tiles<L> for Lanes<FUSED> {
    #[inline(always)]
    fn tile<const V: usize>(b: &Block<'_>, oy: usize, ox0: usize) -> [[[f32; L]; V]; CB] {
        lane_tile::<FUSED, L, V>(b, oy, ox0)
    }
}

#[inline(always)]
fn lane_tile<const FUSED: bool, const L: usize, const V: usize>(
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
fn store<const L: usize, const V: usize>(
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
pub(super) fn block_rows<const L: usize, T: Tiles<L>>(b: &Block<'_>, out: &mut [f32]) {
    let g = b.g;
    for oy in b.rows.clone() {
        let mut ox0 = 0;
        while ox0 < g.ow {
            // Tiles of 2 vectors (12 accumulators: 3 spilled registers on AVX2, none of
            // AVX-512's 32), a row's odd last vector alone.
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
