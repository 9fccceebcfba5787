//! drif's evaluation of instruction following (REFERENCE.md A).

use aviary_proto::FieldError;
use aviary_proto::metrics::{
    EpisodeMetrics, MetricsAggregate, MetricsReport, MetricsSummary, PathsFile,
};

use crate::math::DVec2;

use super::emd::{earth_movers_distance, path_emd};
use crate::path;

/// Success radius as a fraction of the world's width.
pub const SUCCESS_FRACTION: f64 = 0.1;
/// EMD resampling step as a fraction of the world's width.
pub const RESAMPLE_FRACTION: f64 = 0.02;

/// Metrics of one flown path against its ground truth in a world `world_size` metres wide.
/// Both paths must be non-empty.
pub fn episode_metrics(flown: &[DVec2], gt: &[DVec2], world_size: f64) -> EpisodeMetrics {
    let step = RESAMPLE_FRACTION * world_size;
    let stop = flown.last().copied().unwrap_or_default();
    let goal = gt.last().copied().unwrap_or_default();
    let stop_distance = (stop - goal).length();
    let success = stop_distance <= SUCCESS_FRACTION * world_size;
    let emd = path_emd(flown, gt, step);
    let start = flown.first().copied().unwrap_or_default();
    let baseline = earth_movers_distance(&[start], &path::resample(gt, step));
    let nemd = if baseline > 1e-12 {
        emd / baseline
    } else if emd > 1e-12 {
        1.0
    } else {
        0.0
    };
    let semd = (if success { 1.0 - nemd } else { 0.0 }).max(0.0);
    EpisodeMetrics {
        success,
        stop_distance,
        emd,
        nemd,
        semd,
    }
}

fn aggregate(items: &[EpisodeMetrics]) -> MetricsAggregate {
    let n = items.len();
    if n == 0 {
        return MetricsAggregate {
            n: 0,
            success_rate: 0.0,
            mean_emd: 0.0,
            mean_nemd: 0.0,
            mean_semd: 0.0,
            mean_stop_distance: 0.0,
            median_stop_distance: 0.0,
        };
    }
    let mean = |f: &dyn Fn(&EpisodeMetrics) -> f64| items.iter().map(f).sum::<f64>() / n as f64;
    let mut stops: Vec<f64> = items.iter().map(|m| m.stop_distance).collect();
    stops.sort_by(|a, b| a.total_cmp(b));
    let median = if n % 2 == 1 {
        stops[n / 2]
    } else {
        0.5 * (stops[n / 2 - 1] + stops[n / 2])
    };
    MetricsAggregate {
        n,
        success_rate: mean(&|m| if m.success { 1.0 } else { 0.0 }),
        mean_emd: mean(&|m| m.emd),
        mean_nemd: mean(&|m| m.nemd),
        mean_semd: mean(&|m| m.semd),
        mean_stop_distance: mean(&|m| m.stop_distance),
        median_stop_distance: median,
    }
}

/// Aggregates overall and split by whether the goal was visible from the start.
pub fn summarise(items: &[EpisodeMetrics], goal_visible: &[bool]) -> MetricsSummary {
    let vis: Vec<EpisodeMetrics> = items
        .iter()
        .zip(goal_visible)
        .filter(|(_, v)| **v)
        .map(|(m, _)| *m)
        .collect();
    let hid: Vec<EpisodeMetrics> = items
        .iter()
        .zip(goal_visible)
        .filter(|(_, v)| !**v)
        .map(|(m, _)| *m)
        .collect();
    MetricsSummary {
        all: aggregate(items),
        goal_visible: aggregate(&vis),
        goal_not_visible: aggregate(&hid),
    }
}

fn check_points(field: &str, pts: &[[f64; 2]]) -> Result<Vec<DVec2>, FieldError> {
    if pts.is_empty() {
        return Err(FieldError::new(field, "needs at least one point"));
    }
    pts.iter()
        .enumerate()
        .map(|(i, p)| {
            if p[0].is_finite() && p[1].is_finite() {
                Ok(DVec2::new(p[0], p[1]))
            } else {
                Err(FieldError::new(
                    format!("{field}[{i}]"),
                    "coordinates must be finite numbers",
                ))
            }
        })
        .collect()
}

/// Scores a paths file (`aviary metrics --paths`), validating it first.
pub fn score_paths(file: &PathsFile) -> Result<MetricsReport, FieldError> {
    if !(file.world_size.is_finite() && file.world_size > 0.0) {
        return Err(FieldError::new(
            "world_size",
            format!(
                "must be a positive number of metres, got {}",
                file.world_size
            ),
        ));
    }
    let mut episodes = Vec::with_capacity(file.episodes.len());
    let mut visible = Vec::with_capacity(file.episodes.len());
    for (i, e) in file.episodes.iter().enumerate() {
        let flown = check_points(&format!("episodes[{i}].path"), &e.path)?;
        let gt = check_points(&format!("episodes[{i}].gt"), &e.gt)?;
        episodes.push(episode_metrics(&flown, &gt, file.world_size));
        visible.push(e.goal_visible);
    }
    let summary = summarise(&episodes, &visible);
    Ok(MetricsReport { episodes, summary })
}

#[cfg(test)]
mod tests {
    use super::*;
    use aviary_proto::metrics::PathEpisode;

    #[test]
    fn hand_computed_cases() {
        let gt = vec![DVec2::ZERO, DVec2::new(2.0, 0.0)];
        // Perfect path.
        let m = episode_metrics(&gt, &gt, 4.7);
        assert!(m.success && m.emd < 1e-12 && m.nemd < 1e-12 && (m.semd - 1.0).abs() < 1e-12);
        // Shifted sideways by 0.3 m: EMD 0.3; the stop is 0.3 m from the goal (success in a
        // 4.7 m world).
        let shifted = vec![DVec2::new(0.0, 0.3), DVec2::new(2.0, 0.3)];
        let m = episode_metrics(&shifted, &gt, 4.7);
        assert!((m.emd - 0.3).abs() < 1e-9 && m.success && (m.stop_distance - 0.3).abs() < 1e-12);
        // Staying at the start: the baseline itself, nEMD 1, failure.
        let m = episode_metrics(&[DVec2::ZERO], &gt, 4.7);
        assert!((m.nemd - 1.0).abs() < 1e-12 && !m.success && m.semd == 0.0);
        assert!(
            (m.emd - 1.0).abs() < 0.01,
            "mean distance of [0,2] to 0 is 1: {}",
            m.emd
        );
    }

    #[test]
    fn summaries_split_by_visibility() {
        let file = PathsFile {
            world_size: 4.7,
            episodes: vec![
                PathEpisode {
                    path: vec![[0.0, 0.0], [2.0, 0.0]],
                    gt: vec![[0.0, 0.0], [2.0, 0.0]],
                    goal_visible: true,
                },
                PathEpisode {
                    path: vec![[0.0, 0.0]],
                    gt: vec![[0.0, 0.0], [2.0, 0.0]],
                    goal_visible: false,
                },
                PathEpisode {
                    path: vec![[0.0, 0.0], [1.0, 0.0]],
                    gt: vec![[0.0, 0.0], [2.0, 0.0]],
                    goal_visible: false,
                },
            ],
        };
        let r = score_paths(&file).expect("valid");
        assert_eq!(r.summary.all.n, 3);
        assert_eq!(r.summary.goal_visible.n, 1);
        assert!((r.summary.all.success_rate - 1.0 / 3.0).abs() < 1e-12);
        assert!((r.summary.goal_not_visible.median_stop_distance - 1.5).abs() < 1e-12);
        assert!((r.summary.all.median_stop_distance - 1.0).abs() < 1e-12);
        let bad = PathsFile {
            world_size: 4.7,
            episodes: vec![PathEpisode {
                path: vec![],
                gt: vec![[0.0, 0.0]],
                goal_visible: false,
            }],
        };
        assert_eq!(
            score_paths(&bad).err().map(|e| e.field),
            Some("episodes[0].path".to_string())
        );
    }
}
