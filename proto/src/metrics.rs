//! Input and output of path metrics (`aviary metrics --paths FILE.json`).

use serde::{Deserialize, Serialize};

use crate::pose::Point2;

/// The file `aviary metrics --paths` reads.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PathsFile {
    /// Side of the world, metres; sets the success radius (10%) and the EMD resampling step
    /// (2%).
    pub world_size: f64,
    /// The episodes to score.
    pub episodes: Vec<PathEpisode>,
}

/// One flown path and its ground truth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PathEpisode {
    /// Flown path on the ground plane, metres; its last point is where the drone stopped.
    pub path: Vec<Point2>,
    /// Ground-truth path, metres; its last point is the goal.
    pub gt: Vec<Point2>,
    /// Whether the goal was visible from the start (splits the summary).
    #[serde(default)]
    pub goal_visible: bool,
}

/// Metrics of one episode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMetrics {
    /// Stopped within 10% of the world width of the goal.
    pub success: bool,
    /// Distance from the stop point to the goal, metres.
    pub stop_distance: f64,
    /// Earth mover's distance between the resampled paths, metres.
    pub emd: f64,
    /// EMD divided by the EMD of the start point alone to the ground truth.
    pub nemd: f64,
    /// Success-weighted EMD score: `max(success * (1 - nemd), 0)`.
    pub semd: f64,
}

/// Aggregates over a set of episodes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MetricsAggregate {
    /// Number of episodes in the group.
    pub n: usize,
    /// Fraction of successes (0 when the group is empty).
    pub success_rate: f64,
    /// Mean EMD, metres.
    pub mean_emd: f64,
    /// Mean nEMD.
    pub mean_nemd: f64,
    /// Mean SEMD.
    pub mean_semd: f64,
    /// Mean stop distance, metres.
    pub mean_stop_distance: f64,
    /// Median stop distance, metres.
    pub median_stop_distance: f64,
}

/// Aggregates overall and split by goal visibility at the start.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MetricsSummary {
    /// All episodes.
    pub all: MetricsAggregate,
    /// Episodes whose goal was visible from the start.
    pub goal_visible: MetricsAggregate,
    /// Episodes whose goal was not visible from the start.
    pub goal_not_visible: MetricsAggregate,
}

/// What `aviary metrics` prints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MetricsReport {
    /// Per-episode metrics, in input order.
    pub episodes: Vec<EpisodeMetrics>,
    /// Aggregates.
    pub summary: MetricsSummary,
}

/// The 95% Wilson score interval of a success rate: `successes` of `n` episodes, as
/// `[low, high]` fractions (`[0, 1]` when `n` is 0). Unlike the normal approximation it
/// stays inside [0, 1] and is honest at 0 or n successes, which small evaluations hit.
pub fn wilson_interval(successes: usize, n: usize) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    const Z: f64 = 1.959_963_984_540_054;
    let (k, n) = (successes.min(n) as f64, n as f64);
    let p = k / n;
    let d = 1.0 + Z * Z / n;
    let centre = (p + Z * Z / (2.0 * n)) / d;
    let half = Z * (p * (1.0 - p) / n + Z * Z / (4.0 * n * n)).sqrt() / d;
    [(centre - half).max(0.0), (centre + half).min(1.0)]
}

#[cfg(test)]
mod wilson_tests {
    use super::wilson_interval;

    #[test]
    fn wilson_matches_hand_computed_intervals() {
        // 8 of 10: p = 0.8, z^2 = 3.8415; centre = (0.8 + 0.19207) / 1.38415 = 0.71674,
        // half = 1.96 sqrt(0.016 + 0.0096037) / 1.38415 = 0.22658.
        let [lo, hi] = wilson_interval(8, 10);
        assert!(
            (lo - 0.4902).abs() < 1e-3 && (hi - 0.9433).abs() < 1e-3,
            "{lo} {hi}"
        );
        // 0 of 20: [0, z^2 / (n + z^2)] = [0, 0.1611].
        let [lo, hi] = wilson_interval(0, 20);
        assert!(lo.abs() < 1e-12 && (hi - 0.1611).abs() < 1e-3, "{lo} {hi}");
        let [lo, hi] = wilson_interval(20, 20);
        assert!(
            (lo - 0.8389).abs() < 1e-3 && (hi - 1.0).abs() < 1e-12,
            "{lo} {hi}"
        );
        assert_eq!(wilson_interval(0, 0), [0.0, 1.0]);
    }
}
