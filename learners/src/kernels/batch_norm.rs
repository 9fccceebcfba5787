//! Batch normalisation in training (each channel standardised with the batch's mean and biased
//! variance over all images and pixels, then scaled and shifted), optionally followed by a
//! leaky ReLU, and its gradients: per-channel statistics in parallel over channels, the
//! element-wise passes in parallel over planes.
//!
//! burn's `batch_norm_train` is composed from transposes, reductions and broadcasts, most on
//! one thread, and ResNet8 has one before every convolution.

use rayon::prelude::*;

/// Sizes of one batch normalisation: `[batch, channels, pixels]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BnGeometry {
    /// Images.
    pub batch: usize,
    /// Channels (each with its own statistics, scale and shift).
    pub channels: usize,
    /// Elements per plane (height times width).
    pub pixels: usize,
}

impl BnGeometry {
    fn plane(&self, x: &[f32], image: usize, channel: usize) -> std::ops::Range<usize> {
        let start = (image * self.channels + channel) * self.pixels;
        debug_assert!(start + self.pixels <= x.len());
        start..start + self.pixels
    }
}

/// The forward pass's results.
#[derive(Debug, Clone)]
pub struct BnForward {
    /// `act(gamma * normalised + beta)`, shaped like the input.
    pub output: Vec<f32>,
    /// `(x - mean) / sqrt(var + eps)`, shaped like the input.
    pub normalised: Vec<f32>,
    /// Per-channel batch mean.
    pub mean: Vec<f32>,
    /// Per-channel biased batch variance.
    pub variance: Vec<f32>,
    /// Per-channel `1 / sqrt(var + eps)`.
    pub inv_std: Vec<f32>,
}

/// `leaky_relu(gamma[c] * (x - mean[c]) / sqrt(var[c] + eps) + beta[c], slope)` with the
/// batch's statistics (`slope` `None`: no activation).
pub fn forward_train(
    x: &[f32],
    gamma: &[f32],
    beta: &[f32],
    eps: f32,
    slope: Option<f32>,
    g: &BnGeometry,
) -> BnForward {
    let (c, n) = (g.channels, g.pixels);
    assert_eq!(x.len(), g.batch * c * n, "input size");
    assert!(gamma.len() == c && beta.len() == c, "affine sizes");
    let count = (g.batch * n).max(1) as f64;
    let stats: Vec<(f32, f32, f32)> = (0..c)
        .into_par_iter()
        .with_min_len(super::min_items(g.batch * n))
        .map(|ch| {
            let planes = || (0..g.batch).flat_map(move |b| x[g.plane(x, b, ch)].iter());
            let mean = planes().map(|v| f64::from(*v)).sum::<f64>() / count;
            let var = planes()
                .map(|v| (f64::from(*v) - mean).powi(2))
                .sum::<f64>()
                / count;
            let inv = 1.0 / (var + f64::from(eps)).sqrt();
            (mean as f32, var as f32, inv as f32)
        })
        .collect();
    let mut output = super::zeroed(x.len());
    let mut normalised = super::zeroed(x.len());
    if n > 0 {
        output
            .par_chunks_mut(n)
            .zip(normalised.par_chunks_mut(n))
            .zip(x.par_chunks(n))
            .with_min_len(super::min_items(n))
            .enumerate()
            .for_each(|(plane, ((y, xh), x))| {
                let ch = plane % c;
                let (mean, _, inv) = stats[ch];
                let (ga, be) = (gamma[ch], beta[ch]);
                for ((y, xh), x) in y.iter_mut().zip(xh.iter_mut()).zip(x) {
                    let h = (x - mean) * inv;
                    *xh = h;
                    let v = h * ga + be;
                    *y = match slope {
                        Some(s) if v < 0.0 => v * s,
                        _ => v,
                    };
                }
            });
    }
    BnForward {
        output,
        normalised,
        mean: stats.iter().map(|s| s.0).collect(),
        variance: stats.iter().map(|s| s.1).collect(),
        inv_std: stats.iter().map(|s| s.2).collect(),
    }
}

/// Gradients `(dx, dgamma, dbeta)` from the output gradient `grad`, the forward pass's
/// `output` (for the activation's derivative) and `normalised`, and the per-channel
/// `inv_std`.
pub fn backward(
    grad: &[f32],
    output: &[f32],
    normalised: &[f32],
    inv_std: &[f32],
    gamma: &[f32],
    slope: Option<f32>,
    g: &BnGeometry,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let (c, n) = (g.channels, g.pixels);
    assert!(
        grad.len() == g.batch * c * n
            && output.len() == grad.len()
            && normalised.len() == grad.len(),
        "gradient and saved sizes"
    );
    assert!(inv_std.len() == c && gamma.len() == c, "per-channel sizes");
    // The gradient reaching the normalisation, through the activation.
    let through = |i: usize| match slope {
        Some(s) if output[i] <= 0.0 => grad[i] * s,
        _ => grad[i],
    };
    let sums: Vec<(f64, f64)> = (0..c)
        .into_par_iter()
        .with_min_len(super::min_items(g.batch * n))
        .map(|ch| {
            let mut sg = 0f64;
            let mut sgx = 0f64;
            for b in 0..g.batch {
                for i in g.plane(grad, b, ch) {
                    let gz = through(i);
                    sg += f64::from(gz);
                    sgx += f64::from(gz * normalised[i]);
                }
            }
            (sg, sgx)
        })
        .collect();
    let count = (g.batch * n).max(1) as f64;
    let mut dx = super::zeroed(grad.len());
    if n > 0 {
        dx.par_chunks_mut(n)
            .with_min_len(super::min_items(n))
            .enumerate()
            .for_each(|(plane, d)| {
                let ch = plane % c;
                let (sg, sgx) = sums[ch];
                let (mg, mgx) = ((sg / count) as f32, (sgx / count) as f32);
                let scale = gamma[ch] * inv_std[ch];
                let base = plane * n;
                for (j, d) in d.iter_mut().enumerate() {
                    let i = base + j;
                    *d = scale * (through(i) - mg - normalised[i] * mgx);
                }
            });
    }
    let dgamma = sums.iter().map(|s| s.1 as f32).collect();
    let dbeta = sums.iter().map(|s| s.0 as f32).collect();
    (dx, dgamma, dbeta)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn noise(n: usize, seed: u32) -> Vec<f32> {
        (0..n)
            .map(|i| ((i as f32 + seed as f32 * 0.71) * 12.9898).sin() * 2.0 + 0.3)
            .collect()
    }

    /// Finite differences of `L = sum(y * r)` (with and without a ReLU) against the analytic
    /// gradients, in f64.
    #[test]
    fn gradients_match_finite_differences() {
        let g = BnGeometry {
            batch: 3,
            channels: 2,
            pixels: 4,
        };
        let len = 24;
        let x: Vec<f64> = noise(len, 2).iter().map(|v| f64::from(*v)).collect();
        let gamma = [1.5f32, -0.7];
        let beta = [0.2f32, 0.1];
        let r = noise(len, 3);
        for slope in [None, Some(0.0f32), Some(0.1)] {
            let loss = |x: &[f64]| -> f64 {
                let mut l = 0.0;
                for ch in 0..2 {
                    let idx: Vec<usize> = (0..3)
                        .flat_map(|b| ((b * 2 + ch) * 4)..((b * 2 + ch) * 4 + 4))
                        .collect();
                    let m = idx.iter().map(|i| x[*i]).sum::<f64>() / 12.0;
                    let v = idx.iter().map(|i| (x[*i] - m).powi(2)).sum::<f64>() / 12.0;
                    for i in idx {
                        let mut y = f64::from(gamma[ch]) * (x[i] - m) / (v + 1e-5).sqrt()
                            + f64::from(beta[ch]);
                        if let Some(s) = slope
                            && y < 0.0
                        {
                            y *= f64::from(s);
                        }
                        l += y * f64::from(r[i]);
                    }
                }
                l
            };
            let xf: Vec<f32> = x.iter().map(|v| *v as f32).collect();
            let f = forward_train(&xf, &gamma, &beta, 1e-5, slope, &g);
            let (dx, _, dbeta) =
                backward(&r, &f.output, &f.normalised, &f.inv_std, &gamma, slope, &g);
            let h = 1e-6;
            for i in 0..len {
                let (mut a, mut b) = (x.clone(), x.clone());
                a[i] += h;
                b[i] -= h;
                let fd = (loss(&a) - loss(&b)) / (2.0 * h);
                assert!(
                    (fd - f64::from(dx[i])).abs() < 2e-3,
                    "{slope:?} dx[{i}] {fd} vs {}",
                    dx[i]
                );
            }
            if slope.is_none() {
                // dbeta = sum of the output gradient per channel.
                let want: f32 = (0..3)
                    .flat_map(|b| (b * 8)..(b * 8 + 4))
                    .map(|i| r[i])
                    .sum();
                assert!((dbeta[0] - want).abs() < 1e-5);
            }
        }
    }
}
