//! 2-D max pooling with the argmax of every window kept for the backward pass.

use rayon::prelude::*;

/// Sizes of one max-pooling operation (NCHW, padding counts as minus infinity).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PoolGeometry {
    /// Images times channels.
    pub planes: usize,
    /// Input height.
    pub h: usize,
    /// Input width.
    pub w: usize,
    /// Window `[y, x]`.
    pub kernel: [usize; 2],
    /// Stride `[y, x]`.
    pub stride: [usize; 2],
    /// Padding `[y, x]` on both sides.
    pub padding: [usize; 2],
    /// Output height.
    pub oh: usize,
    /// Output width.
    pub ow: usize,
}

impl PoolGeometry {
    /// The geometry for input `[b, c, h, w]`.
    pub fn new(
        x: [usize; 4],
        kernel: [usize; 2],
        stride: [usize; 2],
        padding: [usize; 2],
    ) -> Result<Self, String> {
        let [b, c, h, w] = x;
        if kernel.contains(&0) || stride.contains(&0) {
            return Err("kernel and stride must be positive".into());
        }
        if padding[0] * 2 > kernel[0] || padding[1] * 2 > kernel[1] {
            return Err("padding may be at most half the window".into());
        }
        let out = |s: usize, k: usize, st: usize, p: usize| {
            (s + 2 * p).checked_sub(k).map(|v| v / st + 1)
        };
        let (Some(oh), Some(ow)) = (
            out(h, kernel[0], stride[0], padding[0]),
            out(w, kernel[1], stride[1], padding[1]),
        ) else {
            return Err(format!(
                "window {kernel:?} does not fit the padded {h}x{w} input"
            ));
        };
        Ok(Self {
            planes: b * c,
            h,
            w,
            kernel,
            stride,
            padding,
            oh,
            ow,
        })
    }
}

/// Max pooling: the outputs and, for each, the index of the winning input within its plane.
pub fn forward(x: &[f32], g: &PoolGeometry) -> (Vec<f32>, Vec<u32>) {
    let (plane_in, plane_out) = (g.h * g.w, g.oh * g.ow);
    assert_eq!(x.len(), g.planes * plane_in, "input size");
    let mut out = super::zeroed(g.planes * plane_out);
    let mut arg = vec![0u32; g.planes * plane_out];
    out.par_chunks_mut(plane_out)
        .zip(arg.par_chunks_mut(plane_out))
        .zip(x.par_chunks(plane_in))
        .with_min_len(8)
        .for_each_with(Vec::new(), |phased, ((o, a), xp)| {
            pool_plane(xp, o, a, g, phased)
        });
    (out, arg)
}

/// Output columns `[lo, hi)` whose tap at column offset `off` lands inside a row of `w`, and
/// where the input column of output `lo` sits in the row split into `sx` phases of `pw`.
fn tap_span(off: isize, sx: usize, w: usize, ow: usize, pw: usize) -> (usize, usize, usize) {
    let lo = ((-off).max(0) as usize).div_ceil(sx).min(ow);
    let hi = ((w as isize - off).max(0) as usize)
        .div_ceil(sx)
        .clamp(lo, ow);
    let ix = ((lo * sx) as isize + off).max(0) as usize;
    (lo, hi, (ix % sx) * pw + ix / sx)
}

/// Pools one plane in two branch-free passes per output row: the window maxima, then each
/// window's first tap equal to its maximum (window order: rows, then columns). Rows are first
/// split into column phases (as for strided convolution) so that every tap reads a contiguous
/// run, and taps are the outer loops, so the inner loops vectorise. (A window-at-a-time scan
/// with compare-and-branch was mispredicted on real data and ran at ~4 ns per tap.) A plane
/// holding NaN takes [`pool_plane_nan`] so NaN propagates.
fn pool_plane(xp: &[f32], o: &mut [f32], a: &mut [u32], g: &PoolGeometry, phased: &mut Vec<f32>) {
    // A fold, not `any`: without the early exit the scan vectorises.
    if xp.iter().fold(false, |nan, v| nan | v.is_nan()) {
        return pool_plane_nan(xp, o, a, g);
    }
    const NONE: u32 = u32::MAX;
    let [kh, kw] = g.kernel;
    let [sy, sx] = g.stride;
    let [py, px] = g.padding;
    let pw = g.w.div_ceil(sx);
    phased.clear();
    phased.resize(g.h * sx * pw, 0.0);
    for (row, dst) in xp.chunks_exact(g.w).zip(phased.chunks_exact_mut(sx * pw)) {
        for (p, phase) in dst.chunks_exact_mut(pw).enumerate() {
            for (d, v) in phase.iter_mut().zip(row.iter().skip(p).step_by(sx)) {
                *d = *v;
            }
        }
    }
    let spans: Vec<(usize, usize, usize)> = (0..kw)
        .map(|j| tap_span(j as isize - px as isize, sx, g.w, g.ow, pw))
        .collect();
    for oy in 0..g.oh {
        let best = &mut o[oy * g.ow..(oy + 1) * g.ow];
        let at = &mut a[oy * g.ow..(oy + 1) * g.ow];
        best.fill(f32::NEG_INFINITY);
        at.fill(NONE);
        let rows = (0..kh).filter_map(|i| {
            let iy = (oy * sy + i) as isize - py as isize;
            (iy >= 0 && iy < g.h as isize).then_some(iy as usize)
        });
        for iy in rows.clone() {
            let row = &phased[iy * sx * pw..(iy + 1) * sx * pw];
            for &(lo, hi, start) in &spans {
                for (b, &v) in best[lo..hi].iter_mut().zip(&row[start..]) {
                    *b = b.max(v);
                }
            }
        }
        for iy in rows {
            let row = &phased[iy * sx * pw..(iy + 1) * sx * pw];
            for (j, &(lo, hi, start)) in spans.iter().enumerate() {
                // Plane index of output `lo`'s tap; each later output is `sx` further on.
                let first = (iy * g.w) as isize + (lo * sx) as isize + j as isize - px as isize;
                for (k, ((a, &b), &v)) in at[lo..hi]
                    .iter_mut()
                    .zip(&best[lo..hi])
                    .zip(&row[start..])
                    .enumerate()
                {
                    // All ones where this tap is the first maximum, else zero.
                    let hit = (u32::from(*a == NONE) & u32::from(v == b)).wrapping_neg();
                    let index = (first + (k * sx) as isize) as u32;
                    *a ^= (*a ^ index) & hit;
                }
            }
        }
    }
}

/// [`pool_plane`] for planes holding NaN: one scan per window, NaN wins.
fn pool_plane_nan(xp: &[f32], o: &mut [f32], a: &mut [u32], g: &PoolGeometry) {
    for oy in 0..g.oh {
        let y0 = (oy * g.stride[0]) as isize - g.padding[0] as isize;
        let ys = y0.max(0) as usize..((y0 + g.kernel[0] as isize).min(g.h as isize)) as usize;
        for ox in 0..g.ow {
            let x0 = (ox * g.stride[1]) as isize - g.padding[1] as isize;
            let xs = x0.max(0) as usize..((x0 + g.kernel[1] as isize).min(g.w as isize)) as usize;
            let (mut best, mut at) = (f32::NEG_INFINITY, ys.start * g.w + xs.start);
            for y in ys.clone() {
                for xi in xs.clone() {
                    let v = xp[y * g.w + xi];
                    if v > best || (v.is_nan() && !best.is_nan()) {
                        best = v;
                        at = y * g.w + xi;
                    }
                }
            }
            o[oy * g.ow + ox] = best;
            a[oy * g.ow + ox] = at as u32;
        }
    }
}

/// Gradient of max pooling: each output gradient added to its window's winning input.
pub fn backward(grad: &[f32], arg: &[u32], g: &PoolGeometry) -> Vec<f32> {
    let (plane_in, plane_out) = (g.h * g.w, g.oh * g.ow);
    assert_eq!(grad.len(), g.planes * plane_out, "gradient size");
    assert_eq!(arg.len(), grad.len(), "argmax size");
    let mut dx = super::zeroed(g.planes * plane_in);
    dx.par_chunks_mut(plane_in)
        .zip(grad.par_chunks(plane_out))
        .zip(arg.par_chunks(plane_out))
        .for_each(|((d, gp), ap)| {
            for (gv, a) in gp.iter().zip(ap) {
                d[*a as usize] += gv;
            }
        });
    dx
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pools_like_the_definition_and_routes_gradients_to_the_winners() {
        let g = PoolGeometry::new([1, 2, 5, 6], [3, 3], [2, 2], [1, 1]).expect("geometry");
        assert_eq!((g.oh, g.ow), (3, 3));
        let x: Vec<f32> = (0..60).map(|i| ((i * 37) % 23) as f32).collect();
        let (out, arg) = forward(&x, &g);
        for p in 0..2 {
            for oy in 0..3 {
                for ox in 0..3 {
                    let mut want = f32::NEG_INFINITY;
                    for dy in 0..3 {
                        for dx in 0..3 {
                            let (y, xx) = ((oy * 2 + dy) as isize - 1, (ox * 2 + dx) as isize - 1);
                            if y >= 0 && xx >= 0 && y < 5 && xx < 6 {
                                want = want.max(x[p * 30 + y as usize * 6 + xx as usize]);
                            }
                        }
                    }
                    let i = p * 9 + oy * 3 + ox;
                    assert_eq!(out[i], want);
                    assert_eq!(x[p * 30 + arg[i] as usize], want);
                }
            }
        }
        let grad: Vec<f32> = (0..18).map(|i| i as f32).collect();
        let dx = backward(&grad, &arg, &g);
        assert!((dx.iter().sum::<f32>() - grad.iter().sum::<f32>()).abs() < 1e-4);
    }
}
