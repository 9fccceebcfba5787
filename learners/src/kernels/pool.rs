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
    let mut out = vec![0f32; g.planes * plane_out];
    let mut arg = vec![0u32; g.planes * plane_out];
    out.par_chunks_mut(plane_out)
        .zip(arg.par_chunks_mut(plane_out))
        .zip(x.par_chunks(plane_in))
        .for_each(|((o, a), xp)| {
            for oy in 0..g.oh {
                let y0 = (oy * g.stride[0]) as isize - g.padding[0] as isize;
                let ys =
                    y0.max(0) as usize..((y0 + g.kernel[0] as isize).min(g.h as isize)) as usize;
                for ox in 0..g.ow {
                    let x0 = (ox * g.stride[1]) as isize - g.padding[1] as isize;
                    let xs = x0.max(0) as usize
                        ..((x0 + g.kernel[1] as isize).min(g.w as isize)) as usize;
                    let (mut best, mut at) = (f32::NEG_INFINITY, ys.start * g.w + xs.start);
                    for y in ys.clone() {
                        let row = &xp[y * g.w..(y + 1) * g.w];
                        for xi in xs.clone() {
                            // `>` keeps the first maximum; NaN wins so it propagates.
                            // Selects rather than branches: the winner is data-dependent and
                            // mispredicted branches cost more than the comparisons.
                            let v = row[xi];
                            let better = v > best || v.is_nan();
                            best = if better { v } else { best };
                            at = if better { y * g.w + xi } else { at };
                        }
                    }
                    o[oy * g.ow + ox] = best;
                    a[oy * g.ow + ox] = at as u32;
                }
            }
        });
    (out, arg)
}

/// Gradient of max pooling: each output gradient added to its window's winning input.
pub fn backward(grad: &[f32], arg: &[u32], g: &PoolGeometry) -> Vec<f32> {
    let (plane_in, plane_out) = (g.h * g.w, g.oh * g.ow);
    assert_eq!(grad.len(), g.planes * plane_out, "gradient size");
    assert_eq!(arg.len(), grad.len(), "argmax size");
    let mut dx = vec![0f32; g.planes * plane_in];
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
