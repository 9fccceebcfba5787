//! im2col and its adjoint col2im for 2-D convolutions, with the per-thread scratch buffers
//! they fill: the matrix-product kernels of [`super::conv`] and the grouped weight gradient
//! both lower a convolution this way.

use std::cell::RefCell;

use rayon::prelude::*;

use super::conv_geometry::ConvGeometry;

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
pub(super) fn with_scratch<R>(len: usize, f: impl FnOnce(&mut [f32]) -> R) -> R {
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
pub(super) fn valid_span(off: isize, s: usize, w: usize, ow: usize) -> (usize, usize) {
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
pub(super) fn im2col(x: &[f32], g: &ConvGeometry, cols: &mut [f32]) {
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
pub(super) fn im2col_phased(
    x: &[f32],
    g: &ConvGeometry,
    cols: &mut [f32],
    pw: usize,
    phases: usize,
) {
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
pub(super) fn col2im(cols: &[f32], g: &ConvGeometry, dx: &mut [f32]) {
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
