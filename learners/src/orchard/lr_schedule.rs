//! Learning-rate schedules.

/// The learning rate at step `step` (0-based) of a stage of `steps` steps that anneals from
/// `start` to `end` along a half cosine: `start` at the first step, `end` at the last, flat
/// near both ends. `start == end` is a constant rate; past the stage's end the rate stays at
/// `end`.
pub fn half_cosine(start: f64, end: f64, step: u64, steps: u64) -> f64 {
    if steps <= 1 {
        return start;
    }
    let t = (step.min(steps - 1) as f64) / ((steps - 1) as f64);
    end + 0.5 * (start - end) * (1.0 + (std::f64::consts::PI * t).cos())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn anneals_from_start_to_end_through_the_midpoint() {
        let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
        assert!(close(half_cosine(1e-3, 1e-4, 0, 101), 1e-3));
        assert!(close(half_cosine(1e-3, 1e-4, 100, 101), 1e-4));
        // Halfway the rate is the mean of the two.
        assert!(close(half_cosine(1e-3, 1e-4, 50, 101), 5.5e-4));
        assert!(close(half_cosine(1e-3, 1e-4, 500, 101), 1e-4));
        assert!(close(half_cosine(3e-4, 3e-4, 37, 101), 3e-4));
        let rates: Vec<f64> = (0..101).map(|s| half_cosine(1e-3, 1e-4, s, 101)).collect();
        assert!(rates.windows(2).all(|w| w[1] <= w[0]), "never rises");
        assert!(close(half_cosine(1e-3, 1e-4, 0, 1), 1e-3));
    }
}
