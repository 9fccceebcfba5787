//! 2-D convolution (NCHW activations, `[cout, cin, kh, kw]` weights, no groups) by im2col and
//! matrix products: forward, input gradient and weight/bias gradients. A transposed
//! convolution is the input gradient of the convolution that has its weight, so the same three
//! kernels serve both.

use std::cell::RefCell;

use rayon::prelude::*;

use super::direct_conv;
use super::gemm::{Mat, matmul};
use super::grouped_weight_grad;

/// Sizes and hyper-parameters of one convolution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvGeometry {
    /// Images in the batch.
    pub batch: usize,
    /// Input channels.
    pub cin: usize,
    /// Input height.
    pub h: usize,
    /// Input width.
    pub w: usize,
    /// Output channels.
    pub cout: usize,
    /// Kernel height.
    pub kh: usize,
    /// Kernel width.
    pub kw: usize,
    /// Stride `[y, x]`.
    pub stride: [usize; 2],
    /// Zero padding `[y, x]` on both sides.
    pub padding: [usize; 2],
    /// Dilation `[y, x]`.
    pub dilation: [usize; 2],
    /// Output height.
    pub oh: usize,
    /// Output width.
    pub ow: usize,
}

impl ConvGeometry {
    /// The geometry of a convolution of input `x = [b, cin, h, w]` with weight
    /// `[cout, cin, kh, kw]`.
    pub fn new(
        x: [usize; 4],
        weight: [usize; 4],
        stride: [usize; 2],
        padding: [usize; 2],
        dilation: [usize; 2],
    ) -> Result<Self, String> {
        let [batch, cin, h, w] = x;
        let [cout, wcin, kh, kw] = weight;
        if wcin != cin {
            return Err(format!(
                "weight expects {wcin} input channels, input has {cin}"
            ));
        }
        if stride.contains(&0) || dilation.contains(&0) || kh == 0 || kw == 0 {
            return Err("stride, dilation and kernel size must be positive".into());
        }
        let out = |size: usize, k: usize, s: usize, p: usize, d: usize| -> Option<usize> {
            let span = d * (k - 1) + 1;
            (size + 2 * p).checked_sub(span).map(|v| v / s + 1)
        };
        let (Some(oh), Some(ow)) = (
            out(h, kh, stride[0], padding[0], dilation[0]),
            out(w, kw, stride[1], padding[1], dilation[1]),
        ) else {
            return Err(format!(
                "kernel {kh}x{kw} does not fit the padded {h}x{w} input"
            ));
        };
        Ok(Self {
            batch,
            cin,
            h,
            w,
            cout,
            kh,
            kw,
            stride,
            padding,
            dilation,
            oh,
            ow,
        })
    }

    /// Rows of the im2col matrix (`cin * kh * kw`).
    pub fn k(&self) -> usize {
        self.cin * self.kh * self.kw
    }

    /// Output pixels per channel.
    pub fn n(&self) -> usize {
        self.oh * self.ow
    }

    pub(super) fn input_len(&self) -> usize {
        self.cin * self.h * self.w
    }

    pub(super) fn output_len(&self) -> usize {
        self.cout * self.n()
    }

    /// Threads each image's matrix product gets: all of the pool's when there are fewer
    /// images than threads (batch-1 inference would otherwise run on one core) and the
    /// product is large enough to pay for the split (at 3M multiply-adds, ResNet8's first
    /// layer, splitting made batch-1 ResNet8 slower), else one.
    fn intra_image_threads(&self) -> usize {
        const SPLIT_MACS: usize = 8 << 20;
        let threads = rayon::current_num_threads();
        if self.batch < threads && self.cout * self.k() * self.n() >= SPLIT_MACS {
            threads
        } else {
            1
        }
    }

    /// For a stride-1, undilated, non-pointwise convolution: its weight flipped in space and
    /// transposed in channels (`[cin, cout, kh, kw]`) and the geometry of the convolution of
    /// the output gradient with it that gives the input gradient.
    fn input_gradient_as_convolution(&self, weight: &[f32]) -> Option<(Vec<f32>, ConvGeometry)> {
        let (kh, kw) = (self.kh, self.kw);
        let [py, px] = self.padding;
        if self.stride != [1, 1] || self.dilation != [1, 1] || self.pointwise() {
            return None;
        }
        if py + 1 > kh || px + 1 > kw {
            return None;
        }
        let g = ConvGeometry::new(
            [self.batch, self.cout, self.oh, self.ow],
            [self.cin, self.cout, kh, kw],
            [1, 1],
            [kh - 1 - py, kw - 1 - px],
            [1, 1],
        )
        .ok()?;
        if (g.oh, g.ow) != (self.h, self.w) {
            return None;
        }
        let mut flipped = vec![0f32; weight.len()];
        for co in 0..self.cout {
            for ci in 0..self.cin {
                for i in 0..kh {
                    for j in 0..kw {
                        flipped[((ci * self.cout + co) * kh + (kh - 1 - i)) * kw + (kw - 1 - j)] =
                            weight[((co * self.cin + ci) * kh + i) * kw + j];
                    }
                }
            }
        }
        Some((flipped, g))
    }

    /// A 1x1 convolution with stride 1 and no padding: the input is its own im2col matrix.
    fn pointwise(&self) -> bool {
        self.kh == 1 && self.kw == 1 && self.stride == [1, 1] && self.padding == [0, 0]
    }
}

thread_local! {
    static SCRATCH: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
    static PHASES: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// Like [`with_scratch`] with a second buffer (for strided inputs split into phases).
pub(super) fn with_phase_scratch<R>(len: usize, f: impl FnOnce(&mut [f32]) -> R) -> R {
    PHASES.with(|s| {
        let mut buf = s.borrow_mut();
        if buf.len() < len {
            buf.resize(len, 0.0);
        }
        f(&mut buf[..len])
    })
}

/// Runs `f` on this thread's scratch buffer of at least `len` elements (reused across calls:
/// fresh multi-megabyte buffers per image cost page faults).
fn with_scratch<R>(len: usize, f: impl FnOnce(&mut [f32]) -> R) -> R {
    SCRATCH.with(|s| {
        let mut buf = s.borrow_mut();
        if buf.len() < len {
            buf.resize(len, 0.0);
        }
        f(&mut buf[..len])
    })
}

/// Valid output columns `[lo, hi)` of a kernel tap at offset `off = j * d - p` with stride
/// `s`: those with `0 <= ox * s + off < w`.
fn valid_span(off: isize, s: usize, w: usize, ow: usize) -> (usize, usize) {
    let s = s as isize;
    let lo = (-off + s - 1).div_euclid(s).clamp(0, ow as isize) as usize;
    let hi = (w as isize - off + s - 1)
        .div_euclid(s)
        .clamp(lo as isize, ow as isize) as usize;
    (lo, hi)
}

/// Writes the im2col matrix (`k x n`, row-major) of one image.
///
/// With a horizontal stride `s > 1` the input is first split into `s` column phases (phase
/// `p` holds columns `p, p + s, ...`), so every kernel tap copies contiguous runs instead of
/// gathering every `s`-th element.
fn im2col(x: &[f32], g: &ConvGeometry, cols: &mut [f32]) {
    let [_, sx] = g.stride;
    if sx == 1 {
        return im2col_phased(x, g, cols, g.w, 1);
    }
    let pw = g.w.div_ceil(sx);
    with_phase_scratch(g.cin * g.h * sx * pw, |phases| {
        for (plane, out) in x
            .chunks_exact(g.h * g.w)
            .zip(phases.chunks_exact_mut(g.h * sx * pw))
        {
            for (row, dst) in plane.chunks_exact(g.w).zip(out.chunks_exact_mut(sx * pw)) {
                split_phases(row, dst, sx, pw);
            }
        }
        im2col_phased(phases, g, cols, pw, sx);
    });
}

/// Splits one input row into `sx` column phases of `pw` elements each (phase `p` holds
/// columns `p, p + sx, ...`). No integer division per element: it dominated im2col's time.
pub(super) fn split_phases(row: &[f32], dst: &mut [f32], sx: usize, pw: usize) {
    if sx == 2 {
        let (even, odd) = dst.split_at_mut(pw);
        for ((e, o), pair) in even.iter_mut().zip(odd.iter_mut()).zip(row.chunks_exact(2)) {
            *e = pair[0];
            *o = pair[1];
        }
        if row.len() % 2 == 1 {
            even[pw - 1] = row[row.len() - 1];
        }
        return;
    }
    for (p, phase) in dst.chunks_exact_mut(pw).enumerate() {
        for (d, v) in phase.iter_mut().zip(row.iter().skip(p).step_by(sx)) {
            *d = *v;
        }
    }
}

/// im2col from an input whose rows are stored as `phases` runs of `pw` elements (the column
/// phases of a stride-`phases` convolution; `phases = 1` is the plain layout).
fn im2col_phased(x: &[f32], g: &ConvGeometry, cols: &mut [f32], pw: usize, phases: usize) {
    let n = g.n();
    let taps = g.kh * g.kw * n;
    let plane = g.h * pw * phases;
    // One image alone (batch-1 inference) fills its channels on the whole pool.
    if g.intra_image_threads() > 1 {
        cols[..g.cin * taps]
            .par_chunks_mut(taps)
            .zip(x[..g.cin * plane].par_chunks(plane))
            .for_each(|(rows, xc)| im2col_channel(xc, g, rows, pw, phases, n));
    } else {
        for (rows, xc) in cols.chunks_mut(taps).zip(x.chunks(plane)).take(g.cin) {
            im2col_channel(xc, g, rows, pw, phases, n);
        }
    }
}

/// The `kh * kw` im2col rows of one input channel `xc` (rows stored as `phases` runs of `pw`),
/// each `n` elements long and `ld` apart in `rows` (`ld > n` when several images share the
/// rows, one column block each).
pub(super) fn im2col_channel(
    xc: &[f32],
    g: &ConvGeometry,
    rows: &mut [f32],
    pw: usize,
    phases: usize,
    ld: usize,
) {
    let n = g.n();
    let [sy, sx] = g.stride;
    let [py, px] = g.padding;
    let [dy, dx] = g.dilation;
    let row_len = pw * phases;
    for i in 0..g.kh {
        for j in 0..g.kw {
            let row = &mut rows[(i * g.kw + j) * ld..][..n];
            let off = (j * dx) as isize - px as isize;
            let (lo, hi) = valid_span(off, sx, g.w, g.ow);
            // Input column of output column `lo`, and where it sits in the phased row.
            let ix = (lo as isize * sx as isize + off).max(0) as usize;
            let start = (ix % sx) * pw + ix / sx;
            for oy in 0..g.oh {
                let dst = &mut row[oy * g.ow..(oy + 1) * g.ow];
                let iy = (oy * sy + i * dy) as isize - py as isize;
                if iy < 0 || iy >= g.h as isize || hi == lo {
                    dst.fill(0.0);
                    continue;
                }
                let src = &xc[iy as usize * row_len..(iy as usize + 1) * row_len];
                dst[..lo].fill(0.0);
                dst[lo..hi].copy_from_slice(&src[start..start + (hi - lo)]);
                dst[hi..].fill(0.0);
            }
        }
    }
}

/// Adds the im2col-shaped gradient `cols` back onto one image's input gradient (the adjoint of
/// [`im2col`]).
fn col2im(cols: &[f32], g: &ConvGeometry, dx: &mut [f32]) {
    let taps = g.kh * g.kw * g.n();
    let plane = g.h * g.w;
    if g.intra_image_threads() > 1 {
        dx[..g.cin * plane]
            .par_chunks_mut(plane)
            .zip(cols[..g.cin * taps].par_chunks(taps))
            .for_each(|(xc, rows)| col2im_channel(rows, g, xc, g.n()));
    } else {
        for (xc, rows) in dx.chunks_mut(plane).zip(cols.chunks(taps)).take(g.cin) {
            col2im_channel(rows, g, xc, g.n());
        }
    }
}

/// Adds one input channel's `kh * kw` im2col rows (each `n` long, `ld` apart in `rows`) back
/// onto its gradient plane `xc`.
pub(super) fn col2im_channel(rows: &[f32], g: &ConvGeometry, xc: &mut [f32], ld: usize) {
    let n = g.n();
    let [sy, sx] = g.stride;
    let [py, px] = g.padding;
    let [dy, ddx] = g.dilation;
    for i in 0..g.kh {
        for j in 0..g.kw {
            let row = &rows[(i * g.kw + j) * ld..][..n];
            let off = (j * ddx) as isize - px as isize;
            let (lo, hi) = valid_span(off, sx, g.w, g.ow);
            if hi == lo {
                continue;
            }
            let first = (lo as isize * sx as isize + off) as usize;
            for oy in 0..g.oh {
                let iy = (oy * sy + i * dy) as isize - py as isize;
                if iy < 0 || iy >= g.h as isize {
                    continue;
                }
                let src = &row[oy * g.ow + lo..oy * g.ow + hi];
                let dst = &mut xc[iy as usize * g.w..(iy as usize + 1) * g.w];
                if sx == 1 {
                    for (a, b) in dst[first..first + (hi - lo)].iter_mut().zip(src) {
                        *a += b;
                    }
                } else {
                    for (a, b) in dst[first..].iter_mut().step_by(sx).zip(src) {
                        *a += b;
                    }
                }
            }
        }
    }
}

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
