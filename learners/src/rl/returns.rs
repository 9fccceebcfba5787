//! Discounted returns and advantage normalisation for PPO (drif uses plain discounted
//! returns, no generalised advantage estimation).

/// Reward-to-go `G_t = r_t + gamma G_{t+1}` of each step of one trajectory. `bootstrap` is
/// the value estimate of the state after the last step when the trajectory was cut off
/// (0 when it ended: a terminal state has no future reward).
pub fn discounted_returns(rewards: &[f32], gamma: f32, bootstrap: f32) -> Vec<f32> {
    let mut out = vec![0f32; rewards.len()];
    let mut g = bootstrap;
    for (o, r) in out.iter_mut().zip(rewards).rev() {
        g = r + gamma * g;
        *o = g;
    }
    out
}

/// `(x - mean) / (std + 1e-8)` over the slice (population standard deviation), in place;
/// a slice of one or fewer elements becomes zeros.
pub fn normalise(x: &mut [f32]) {
    if x.len() < 2 {
        x.iter_mut().for_each(|v| *v = 0.0);
        return;
    }
    let n = x.len() as f64;
    let mean = x.iter().map(|v| f64::from(*v)).sum::<f64>() / n;
    let var = x
        .iter()
        .map(|v| (f64::from(*v) - mean).powi(2))
        .sum::<f64>()
        / n;
    let std = var.sqrt() + 1e-8;
    for v in x.iter_mut() {
        *v = ((f64::from(*v) - mean) / std) as f32;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn returns_match_hand_computed_cases() {
        // gamma 0.5: G2 = 4, G1 = 2 + 0.5 * 4 = 4, G0 = 1 + 0.5 * 4 = 3.
        assert_eq!(
            discounted_returns(&[1.0, 2.0, 4.0], 0.5, 0.0),
            vec![3.0, 4.0, 4.0]
        );
        // A cut-off trajectory bootstraps from the next state's value: G1 = 1 + 0.5 * 10.
        assert_eq!(discounted_returns(&[0.0, 1.0], 0.5, 10.0), vec![3.0, 6.0]);
        // gamma 0.99, step penalty -0.04 over 3 steps.
        let g = discounted_returns(&[-0.04; 3], 0.99, 0.0);
        assert!((g[0] - (-0.04 * (1.0 + 0.99 + 0.9801))).abs() < 1e-6);
        assert!(discounted_returns(&[], 0.99, 1.0).is_empty());
    }

    #[test]
    fn normalising_gives_zero_mean_and_unit_deviation() {
        let mut x = [1.0, 2.0, 3.0, 4.0];
        normalise(&mut x);
        // mean 2.5, population std sqrt(1.25).
        let s = 1.25f32.sqrt();
        for (v, raw) in x.iter().zip([1.0f32, 2.0, 3.0, 4.0]) {
            assert!((v - (raw - 2.5) / s).abs() < 1e-6);
        }
        let mut one = [5.0];
        normalise(&mut one);
        assert_eq!(one, [0.0]);
    }
}
