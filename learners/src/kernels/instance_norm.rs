//! Instance normalisation (every image's every channel standardised over its pixels, then
//! scaled and shifted per channel) and its gradients, one plane per parallel task.
//!
//! burn composes it from a dozen element-wise operations and reductions, each a fresh tensor
//! and most on one thread: in a PVN2 Stage 1 step the feature net's instance norms were the
//! largest part of the main thread's work while the pool waited.

use rayon::prelude::*;

/// Sizes of one instance normalisation: `[batch, channels, pixels]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NormGeometry {
    /// Images.
    pub batch: usize,
    /// Channels (each with its own scale and shift).
    pub channels: usize,
    /// Elements per plane (height times width).
    pub pixels: usize,
}

/// What the forward pass keeps for the backward pass.
#[derive(Debug, Clone)]
pub struct NormSaved {
    /// The standardised input `(x - mean) / sqrt(var + eps)`, shaped like the input.
    pub normalised: Vec<f32>,
    /// `1 / sqrt(var + eps)` per plane (`batch * channels`).
    pub inv_std: Vec<f32>,
}

/// `y = gamma[c] * (x - mean) / sqrt(var + eps) + beta[c]` with each plane's mean and biased
/// variance (as burn's `InstanceNorm`), and what the backward pass needs.
pub fn forward(
    x: &[f32],
    gamma: &[f32],
    beta: &[f32],
    eps: f32,
    g: &NormGeometry,
) -> (Vec<f32>, NormSaved) {
    let n = g.pixels;
    assert_eq!(x.len(), g.batch * g.channels * n, "input size");
    assert!(
        gamma.len() == g.channels && beta.len() == g.channels,
        "affine sizes"
    );
    let mut y = super::zeroed(x.len());
    let mut normalised = super::zeroed(x.len());
    let mut inv_std = vec![0f32; g.batch * g.channels];
    if n == 0 {
        return (
            y,
            NormSaved {
                normalised,
                inv_std,
            },
        );
    }
    y.par_chunks_mut(n)
        .zip(normalised.par_chunks_mut(n))
        .zip(inv_std.par_iter_mut())
        .zip(x.par_chunks(n))
        .with_min_len(super::min_items(n))
        .enumerate()
        .for_each(|(plane, (((y, xh), is), x))| {
            let c = plane % g.channels;
            // f64 sums: a plane has up to 12,288 elements.
            let mean = x.iter().map(|v| f64::from(*v)).sum::<f64>() / n as f64;
            let var = x
                .iter()
                .map(|v| (f64::from(*v) - mean).powi(2))
                .sum::<f64>()
                / n as f64;
            let inv = (1.0 / (var + f64::from(eps)).sqrt()) as f32;
            let mean = mean as f32;
            *is = inv;
            let (ga, be) = (gamma[c], beta[c]);
            for ((y, xh), x) in y.iter_mut().zip(xh.iter_mut()).zip(x) {
                let h = (x - mean) * inv;
                *xh = h;
                *y = h * ga + be;
            }
        });
    (
        y,
        NormSaved {
            normalised,
            inv_std,
        },
    )
}

/// Gradients `(dx, dgamma, dbeta)` from the output gradient `grad`. Per-channel sums are
/// added over the images in order, so the result does not depend on the thread split.
pub fn backward(
    grad: &[f32],
    normalised: &[f32],
    inv_std: &[f32],
    gamma: &[f32],
    g: &NormGeometry,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let n = g.pixels;
    let planes = g.batch * g.channels;
    assert_eq!(grad.len(), planes * n, "gradient size");
    assert!(
        normalised.len() == grad.len() && inv_std.len() == planes,
        "saved sizes"
    );
    let mut dx = super::zeroed(grad.len());
    // Per plane: sum(g) and sum(g * x_hat).
    let mut sums = vec![(0f64, 0f64); planes];
    if n > 0 {
        dx.par_chunks_mut(n)
            .zip(sums.par_iter_mut())
            .zip(grad.par_chunks(n).zip(normalised.par_chunks(n)))
            .with_min_len(super::min_items(n))
            .enumerate()
            .for_each(|(plane, ((dx, s), (gr, xh)))| {
                let c = plane % g.channels;
                let (sg, sgx) = gr.iter().zip(xh).fold((0f64, 0f64), |(a, b), (gv, h)| {
                    (a + f64::from(*gv), b + f64::from(gv * h))
                });
                *s = (sg, sgx);
                // dx = inv_std * gamma * (g - mean(g) - x_hat * mean(g * x_hat)).
                let ga = gamma[c];
                let scale = inv_std[plane] * ga;
                let (mg, mgx) = ((sg / n as f64) as f32, (sgx / n as f64) as f32);
                for ((d, gv), h) in dx.iter_mut().zip(gr).zip(xh) {
                    *d = scale * (gv - mg - h * mgx);
                }
            });
    }
    let mut dgamma = vec![0f64; g.channels];
    let mut dbeta = vec![0f64; g.channels];
    for (plane, (sg, sgx)) in sums.iter().enumerate() {
        let c = plane % g.channels;
        dbeta[c] += sg;
        dgamma[c] += sgx;
    }
    let f32s = |v: Vec<f64>| v.into_iter().map(|x| x as f32).collect::<Vec<f32>>();
    (dx, f32s(dgamma), f32s(dbeta))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn noise(n: usize, seed: u32) -> Vec<f32> {
        (0..n)
            .map(|i| ((i as f32 + seed as f32 * 0.71) * 12.9898).sin() * 2.0 + 0.3)
            .collect()
    }

    #[test]
    fn planes_come_out_standardised_then_scaled() {
        let g = NormGeometry {
            batch: 2,
            channels: 3,
            pixels: 50,
        };
        let x = noise(300, 1);
        let (y, saved) = forward(&x, &[1.0, 2.0, 0.5], &[0.0, 1.0, -1.0], 1e-5, &g);
        for (plane, (yp, hp)) in y.chunks(50).zip(saved.normalised.chunks(50)).enumerate() {
            let mean: f32 = hp.iter().sum::<f32>() / 50.0;
            let var: f32 = hp.iter().map(|v| v * v).sum::<f32>() / 50.0;
            assert!(
                mean.abs() < 1e-5 && (var - 1.0).abs() < 1e-3,
                "{mean} {var}"
            );
            let c = plane % 3;
            let (ga, be) = ([1.0, 2.0, 0.5][c], [0.0, 1.0, -1.0][c]);
            for (a, h) in yp.iter().zip(hp) {
                assert!((a - (h * ga + be)).abs() < 1e-5);
            }
        }
    }

    /// Finite differences of `L = sum(y * r)` against the analytic gradients.
    #[test]
    fn gradients_match_finite_differences() {
        let g = NormGeometry {
            batch: 2,
            channels: 2,
            pixels: 9,
        };
        let x: Vec<f64> = noise(36, 2).iter().map(|v| f64::from(*v)).collect();
        let gamma = [1.5f32, -0.7];
        let beta = [0.2f32, 0.1];
        let r = noise(36, 3);
        let loss = |x: &[f64], gamma: &[f32], beta: &[f32]| -> f64 {
            // Reference in f64.
            let mut l = 0.0;
            for (plane, xp) in x.chunks(9).enumerate() {
                let c = plane % 2;
                let m = xp.iter().sum::<f64>() / 9.0;
                let v = xp.iter().map(|a| (a - m).powi(2)).sum::<f64>() / 9.0;
                for (i, a) in xp.iter().enumerate() {
                    let y = f64::from(gamma[c]) * (a - m) / (v + 1e-5).sqrt() + f64::from(beta[c]);
                    l += y * f64::from(r[plane * 9 + i]);
                }
            }
            l
        };
        let xf: Vec<f32> = x.iter().map(|v| *v as f32).collect();
        let (_, saved) = forward(&xf, &gamma, &beta, 1e-5, &g);
        let (dx, dgamma, dbeta) = backward(&r, &saved.normalised, &saved.inv_std, &gamma, &g);
        let h = 1e-6;
        for i in 0..36 {
            let (mut a, mut b) = (x.clone(), x.clone());
            a[i] += h;
            b[i] -= h;
            let fd = (loss(&a, &gamma, &beta) - loss(&b, &gamma, &beta)) / (2.0 * h);
            assert!(
                (fd - f64::from(dx[i])).abs() < 1e-3,
                "dx[{i}] {fd} vs {}",
                dx[i]
            );
        }
        for c in 0..2 {
            let (mut ga, mut gb) = (gamma, gamma);
            ga[c] += 1e-3;
            gb[c] -= 1e-3;
            let fd = (loss(&x, &ga, &beta) - loss(&x, &gb, &beta)) / 2e-3;
            assert!(
                (fd - f64::from(dgamma[c])).abs() < 1e-2,
                "dgamma {fd} vs {}",
                dgamma[c]
            );
            let (mut ba, mut bb) = (beta, beta);
            ba[c] += 1e-3;
            bb[c] -= 1e-3;
            let fd = (loss(&x, &gamma, &ba) - loss(&x, &gamma, &bb)) / 2e-3;
            assert!(
                (fd - f64::from(dbeta[c])).abs() < 1e-2,
                "dbeta {fd} vs {}",
                dbeta[c]
            );
        }
    }
}
