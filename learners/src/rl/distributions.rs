//! Log-probabilities, entropies and sampling of the action distributions PVN2's control
//! network emits: Normal (forward speed, yaw rate) and Bernoulli (stop), element-wise over a
//! batch. Differentiable in the distribution's parameters (the PPO loss needs that).

use std::f32::consts::PI;

use burn::tensor::Tensor;
use burn::tensor::activation::{log_sigmoid, sigmoid};
use rand::RngExt;

/// `log N(x; mean, std)` for each element.
pub fn normal_log_prob<const D: usize>(x: Tensor<D>, mean: Tensor<D>, std: Tensor<D>) -> Tensor<D> {
    let z = (x - mean) / std.clone();
    z.powi_scalar(2)
        .mul_scalar(-0.5)
        .sub(std.log())
        .sub_scalar(0.5 * (2.0 * PI).ln())
}

/// Differential entropy of `N(mean, std)` for each element, nats: `0.5 ln(2 pi e std^2)`.
pub fn normal_entropy<const D: usize>(std: Tensor<D>) -> Tensor<D> {
    std.log().add_scalar(0.5 + 0.5 * (2.0 * PI).ln())
}

/// `log P(x)` of a Bernoulli with `P(1) = sigmoid(logit)`, for `x` in {0, 1}.
pub fn bernoulli_log_prob<const D: usize>(x: Tensor<D>, logit: Tensor<D>) -> Tensor<D> {
    let one_minus_x = x.clone().neg().add_scalar(1.0);
    x * log_sigmoid(logit.clone()) + one_minus_x * log_sigmoid(logit.neg())
}

/// Entropy of a Bernoulli with `P(1) = sigmoid(logit)`, nats.
pub fn bernoulli_entropy<const D: usize>(logit: Tensor<D>) -> Tensor<D> {
    let p = sigmoid(logit.clone());
    let q = p.clone().neg().add_scalar(1.0);
    (p * log_sigmoid(logit.clone()) + q * log_sigmoid(logit.neg())).neg()
}

/// A sample of `N(mean, std)` (Box-Muller on the seeded stream `rng`).
pub fn sample_normal(rng: &mut impl RngExt, mean: f32, std: f32) -> f32 {
    // `1 - u` keeps the logarithm's argument in (0, 1].
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random::<f64>();
    let z = (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos();
    mean + std * z as f32
}

/// A sample (0 or 1) of a Bernoulli with `P(1) = sigmoid(logit)`.
pub fn sample_bernoulli(rng: &mut impl RngExt, logit: f32) -> f32 {
    let p = 1.0 / (1.0 + (-f64::from(logit)).exp());
    if rng.random::<f64>() < p { 1.0 } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use burn::tensor::{Device, TensorData};

    use super::*;
    use crate::tensors::to_vec;

    fn t(v: &[f32], device: &Device) -> Tensor<1> {
        Tensor::from_data(TensorData::new(v.to_vec(), [v.len()]), device)
    }

    fn close(got: &[f32], want: &[f64]) {
        for (g, w) in got.iter().zip(want) {
            assert!((f64::from(*g) - w).abs() < 1e-5, "{got:?} vs {want:?}");
        }
    }

    #[test]
    fn normal_matches_its_closed_forms() -> Result<(), crate::LearnError> {
        let d = Device::flex();
        let (x, m, s) = ([0.0, 1.5, -2.0], [0.0, 0.5, 1.0], [1.0, 2.0, 0.25]);
        let lp = to_vec(normal_log_prob(t(&x, &d), t(&m, &d), t(&s, &d)))?;
        let want: Vec<f64> = (0..3)
            .map(|i| {
                let (x, m, s) = (f64::from(x[i]), f64::from(m[i]), f64::from(s[i]));
                -((x - m) * (x - m)) / (2.0 * s * s)
                    - s.ln()
                    - 0.5 * (2.0 * std::f64::consts::PI).ln()
            })
            .collect();
        close(&lp, &want);
        // N(0, 1) at its mean: -0.5 ln(2 pi).
        assert!((f64::from(lp[0]) + 0.918_938_533).abs() < 1e-6);
        let h = to_vec(normal_entropy(t(&s, &d)))?;
        let want: Vec<f64> = s
            .iter()
            .map(|s| {
                0.5 * (2.0 * std::f64::consts::PI * std::f64::consts::E * f64::from(*s).powi(2))
                    .ln()
            })
            .collect();
        close(&h, &want);
        Ok(())
    }

    #[test]
    fn bernoulli_matches_its_closed_forms() -> Result<(), crate::LearnError> {
        let d = Device::flex();
        let logits = [0.0f32, 2.0, -3.0, 0.7];
        let xs = [1.0f32, 1.0, 1.0, 0.0];
        let lp = to_vec(bernoulli_log_prob(t(&xs, &d), t(&logits, &d)))?;
        let h = to_vec(bernoulli_entropy(t(&logits, &d)))?;
        let p = |l: f32| 1.0 / (1.0 + (-f64::from(l)).exp());
        let want_lp: Vec<f64> = logits
            .iter()
            .zip(&xs)
            .map(|(l, x)| {
                if *x == 1.0 {
                    p(*l).ln()
                } else {
                    (1.0 - p(*l)).ln()
                }
            })
            .collect();
        let want_h: Vec<f64> = logits
            .iter()
            .map(|l| -(p(*l) * p(*l).ln() + (1.0 - p(*l)) * (1.0 - p(*l)).ln()))
            .collect();
        close(&lp, &want_lp);
        close(&h, &want_h);
        // A fair coin: log 0.5 and ln 2.
        assert!((f64::from(h[0]) - std::f64::consts::LN_2).abs() < 1e-6);
        Ok(())
    }

    #[test]
    fn samples_have_the_distributions_moments() {
        let mut rng = aviary_sim::rng::stream(7, 1);
        let n = 20_000;
        let xs: Vec<f64> = (0..n)
            .map(|_| f64::from(sample_normal(&mut rng, 1.5, 0.5)))
            .collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!((mean - 1.5).abs() < 0.02, "mean {mean}");
        assert!((var.sqrt() - 0.5).abs() < 0.02, "std {}", var.sqrt());
        let ones: f64 = (0..n)
            .map(|_| f64::from(sample_bernoulli(&mut rng, 1.0)))
            .sum();
        let p = 1.0 / (1.0 + (-1.0f64).exp());
        assert!((ones / n as f64 - p).abs() < 0.015, "{}", ones / n as f64);
    }
}
