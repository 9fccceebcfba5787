//! The thesis's orchard evaluation (REFERENCE.md B).

use serde::{Deserialize, Serialize};

use aviary_proto::PoseIncrement;

/// One evaluated orchard episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OrchardResult {
    /// Scenario spelling (`head-on`, `hidden`, `no-fruit`).
    pub scenario: String,
    /// Fruit occlusion from the start, 0..1 (none without fruit).
    pub occlusion: Option<f64>,
    /// Reached the pre-grasp pose.
    pub success: bool,
    /// Final distance to the pre-grasp position, metres (none without fruit).
    pub final_position_error_m: Option<f64>,
    /// Final heading error, radians (none without fruit).
    pub final_yaw_error_rad: Option<f64>,
    /// Angle swept around the target tree, radians.
    pub angular_coverage_rad: f64,
}

/// Success rate and count of a group.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Rate {
    /// Episodes in the group.
    pub n: usize,
    /// Fraction that succeeded (0 for an empty group).
    pub success_rate: f64,
}

impl Rate {
    fn of<'a>(items: impl Iterator<Item = &'a OrchardResult>) -> Self {
        let (mut n, mut k) = (0usize, 0usize);
        for r in items {
            n += 1;
            k += usize::from(r.success);
        }
        Self {
            n,
            success_rate: if n > 0 { k as f64 / n as f64 } else { 0.0 },
        }
    }
}

/// Occlusion bin of an occlusion fraction: `floor(occ * 10)`, i.e. bin 0 is 0-10%.
pub fn occlusion_bin(occlusion: f64) -> usize {
    ((occlusion.clamp(0.0, 1.0) * 10.0).floor() as usize).min(9)
}

/// The thesis's table: success head-on, hidden and overall (episodes with fruit), by
/// occlusion bin (0-60% in 10% bins), and mean final pose error and no-fruit coverage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OrchardSummary {
    /// Head-on episodes.
    pub head_on: Rate,
    /// Hidden-fruit episodes.
    pub hidden: Rate,
    /// All episodes with fruit.
    pub overall: Rate,
    /// Bins `[0-10%, 10-20%, ..., 50-60%]` over episodes with fruit.
    pub by_occlusion: Vec<Rate>,
    /// Mean final position error over successful episodes, metres.
    pub mean_final_position_error_m: f64,
    /// Mean angular coverage of no-fruit episodes, radians.
    pub no_fruit_mean_coverage_rad: f64,
    /// No-fruit episodes.
    pub no_fruit_n: usize,
}

/// Summarises a set of orchard results.
pub fn summarise(results: &[OrchardResult]) -> OrchardSummary {
    let with_fruit = || results.iter().filter(|r| r.scenario != "no-fruit");
    let by_occlusion = (0..6)
        .map(|b| {
            Rate::of(
                with_fruit().filter(move |r| r.occlusion.is_some_and(|o| occlusion_bin(o) == b)),
            )
        })
        .collect();
    let ok: Vec<f64> = with_fruit()
        .filter(|r| r.success)
        .filter_map(|r| r.final_position_error_m)
        .collect();
    let nf: Vec<f64> = results
        .iter()
        .filter(|r| r.scenario == "no-fruit")
        .map(|r| r.angular_coverage_rad)
        .collect();
    OrchardSummary {
        head_on: Rate::of(results.iter().filter(|r| r.scenario == "head-on")),
        hidden: Rate::of(results.iter().filter(|r| r.scenario == "hidden")),
        overall: Rate::of(with_fruit()),
        by_occlusion,
        mean_final_position_error_m: if ok.is_empty() {
            0.0
        } else {
            ok.iter().sum::<f64>() / ok.len() as f64
        },
        no_fruit_mean_coverage_rad: if nf.is_empty() {
            0.0
        } else {
            nf.iter().sum::<f64>() / nf.len() as f64
        },
        no_fruit_n: nf.len(),
    }
}

/// Position error of each predicted waypoint against its label, centimetres.
pub fn waypoint_errors_cm(predicted: &[PoseIncrement], label: &[PoseIncrement]) -> Vec<f64> {
    predicted
        .iter()
        .zip(label)
        .map(|(p, l)| {
            let (dx, dy, dz) = (p.dx - l.dx, p.dy - l.dy, p.dz - l.dz);
            100.0 * (dx * dx + dy * dy + dz * dz).sqrt()
        })
        .collect()
}

/// Forward (body x) axis of a heading-frame attitude increment.
fn forward(p: &PoseIncrement) -> [f64; 3] {
    let (cy, sy) = (p.dyaw.cos(), p.dyaw.sin());
    let (cp, sp) = (p.dpitch.cos(), p.dpitch.sin());
    [cy * cp, sy * cp, -sp]
}

/// The thesis's DAgger distance: summed over waypoints, Euclidean position error (metres)
/// plus the angle between the predicted and labelled forward axes (radians).
pub fn dagger_distance(predicted: &[PoseIncrement], label: &[PoseIncrement]) -> f64 {
    predicted
        .iter()
        .zip(label)
        .map(|(p, l)| {
            let (dx, dy, dz) = (p.dx - l.dx, p.dy - l.dy, p.dz - l.dz);
            let (a, b) = (forward(p), forward(l));
            let cos = (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]).clamp(-1.0, 1.0);
            (dx * dx + dy * dy + dz * dz).sqrt() + cos.acos()
        })
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn r(s: &str, occ: Option<f64>, ok: bool) -> OrchardResult {
        OrchardResult {
            scenario: s.into(),
            occlusion: occ,
            success: ok,
            final_position_error_m: Some(0.05),
            final_yaw_error_rad: Some(0.01),
            angular_coverage_rad: 1.0,
        }
    }

    #[test]
    fn summary_counts_by_scenario_and_bin() {
        let rs = vec![
            r("head-on", Some(0.05), true),
            r("head-on", Some(0.15), false),
            r("hidden", Some(0.55), true),
            r("hidden", Some(1.0), false),
            r("no-fruit", None, false),
        ];
        let s = summarise(&rs);
        assert_eq!(
            (s.head_on.n, s.hidden.n, s.overall.n, s.no_fruit_n),
            (2, 2, 4, 1)
        );
        assert!((s.overall.success_rate - 0.5).abs() < 1e-12);
        assert_eq!(s.by_occlusion[0].n, 1);
        assert_eq!(s.by_occlusion[1].success_rate, 0.0);
        assert_eq!(s.by_occlusion[5].success_rate, 1.0);
        assert_eq!(occlusion_bin(0.6), 6);
    }

    #[test]
    fn waypoint_error_and_dagger_distance() {
        let a = PoseIncrement {
            dx: 0.3,
            ..Default::default()
        };
        let b = PoseIncrement {
            dx: 0.3,
            dy: 0.04,
            dz: 0.03,
            ..Default::default()
        };
        let e = waypoint_errors_cm(&[a], &[b]);
        assert!((e[0] - 5.0).abs() < 1e-9);
        let turned = PoseIncrement { dyaw: 0.2, ..a };
        assert!((dagger_distance(&[a], &[turned]) - 0.2).abs() < 1e-9);
        assert!((dagger_distance(&[a, a], &[b, b]) - 0.1).abs() < 1e-9);
    }
}
