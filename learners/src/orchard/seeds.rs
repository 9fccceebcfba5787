//! Several training seeds of one configuration (`aviary train orchard --seeds 1,2,3`): each
//! seed trains into `<out>/seed-<n>/` (resumable like any run), and the summary states every
//! headline metric's mean, min and max over the seeds, with each seed's own success rates
//! and their 95% intervals. One run's evaluation cannot tell a method's effect from what one
//! seed (and asynchronous DAgger's timing) happened to give; the spread over seeds can.

use std::path::{Path, PathBuf};

use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use crate::LearnError;
use crate::pipeline::{Progress, write_atomic};

use super::config::OrchardTrainConfig;
use super::eval::GroupResult;
use super::pipeline::{TrainReport, train_orchard};

/// One metric over the seeds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MetricSpread {
    /// Metric name (the report's names: `eval/success_hidden`, ...).
    pub name: String,
    /// Mean over the seeds.
    pub mean: f64,
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
    /// Each seed's value, in the order of `seeds`.
    pub values: Vec<f64>,
}

/// One seed's headline results.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SeedRun {
    /// The training seed.
    pub seed: u64,
    /// Its run directory.
    pub out: PathBuf,
    /// Head-on episodes (rate with its 95% interval).
    pub head_on: GroupResult,
    /// Hidden episodes.
    pub hidden: GroupResult,
    /// Both together.
    pub overall: GroupResult,
    /// Head-on episodes starting 50-60% occluded, where evaluated.
    pub occlusion_50_60: Option<GroupResult>,
    /// Wall time of the run, seconds.
    pub seconds: f64,
}

/// What `--seeds` reports (`<out>/seeds.json`, and `seeds.md`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SeedsReport {
    /// The seeds, in the order they trained.
    pub seeds: Vec<u64>,
    /// Each seed's results.
    pub runs: Vec<SeedRun>,
    /// Every metric's spread over the seeds.
    pub metrics: Vec<MetricSpread>,
}

/// The run directory of `seed` under `out`.
pub fn seed_dir(out: &Path, seed: u64) -> PathBuf {
    out.join(format!("seed-{seed}"))
}

/// Trains `cfg` once per seed (its `seed` replaced) into `<out>/seed-<n>/`, one after the
/// other, and writes the summary to `<out>/seeds.json` and `<out>/seeds.md`.
pub fn train_orchard_seeds(
    cfg: &OrchardTrainConfig,
    seeds: &[u64],
    out: &Path,
    device: &Device,
    progress: &mut dyn Progress,
) -> Result<SeedsReport, LearnError> {
    if seeds.is_empty() {
        return Err(LearnError::Invalid(aviary_proto::FieldError::new(
            "seeds",
            "needs at least one seed",
        )));
    }
    let mut reports = Vec::with_capacity(seeds.len());
    for &seed in seeds {
        let run_cfg = OrchardTrainConfig {
            seed,
            ..cfg.clone()
        };
        progress.log(&format!("training seed {seed}"));
        let dir = seed_dir(out, seed);
        let report = train_orchard(&run_cfg, &dir, device, progress)?;
        reports.push((seed, dir, report));
    }
    let summary = summarize(&reports);
    let path = out.join("seeds.json");
    let json = serde_json::to_vec_pretty(&summary).map_err(|e| LearnError::Data {
        path: path.display().to_string(),
        problem: e.to_string(),
    })?;
    write_atomic(&path, &json)?;
    write_atomic(&out.join("seeds.md"), summary.markdown().as_bytes())?;
    Ok(summary)
}

/// The summary of finished runs `(seed, directory, report)`.
pub fn summarize(reports: &[(u64, PathBuf, TrainReport)]) -> SeedsReport {
    let runs: Vec<SeedRun> = reports
        .iter()
        .map(|(seed, out, r)| SeedRun {
            seed: *seed,
            out: out.clone(),
            head_on: r.eval.head_on.clone(),
            hidden: r.eval.hidden.clone(),
            overall: r.eval.overall.clone(),
            occlusion_50_60: r.eval.occlusion_bins.last().map(|b| b.result.clone()),
            seconds: r.seconds,
        })
        .collect();
    // Every seed's (name, value) list; names in the first report's order.
    let per_seed: Vec<Vec<(String, f64)>> = reports.iter().map(|(_, _, r)| metrics(r)).collect();
    let names: Vec<String> = per_seed
        .first()
        .map(|m| m.iter().map(|(n, _)| n.clone()).collect())
        .unwrap_or_default();
    let metrics = names
        .into_iter()
        .filter_map(|name| {
            let values: Option<Vec<f64>> = per_seed
                .iter()
                .map(|m| m.iter().find(|(n, _)| *n == name).map(|(_, v)| *v))
                .collect();
            spread(name, values?)
        })
        .collect();
    SeedsReport {
        seeds: reports.iter().map(|(s, _, _)| *s).collect(),
        runs,
        metrics,
    }
}

/// A run's metrics: the report's headline numbers, each occlusion bin's success, the
/// no-fruit coverage and the wall time.
fn metrics(r: &TrainReport) -> Vec<(String, f64)> {
    let mut m: Vec<(String, f64)> = r
        .final_metrics()
        .into_iter()
        .map(|(n, v)| (n.to_string(), v))
        .collect();
    for b in &r.eval.occlusion_bins {
        m.push((
            format!(
                "eval/success_occlusion_{:.0}_{:.0}",
                100.0 * b.from,
                100.0 * b.to
            ),
            b.result.success_rate,
        ));
    }
    if r.eval.no_fruit.episodes > 0 {
        m.push((
            "eval/no_fruit_coverage_rad".into(),
            r.eval.no_fruit.mean_coverage_rad,
        ));
    }
    m.push(("wall_seconds".into(), r.seconds));
    m
}

fn spread(name: String, values: Vec<f64>) -> Option<MetricSpread> {
    if values.is_empty() {
        return None;
    }
    let mean = values.iter().sum::<f64>() / values.len() as f64;
    let min = values.iter().copied().fold(f64::INFINITY, f64::min);
    let max = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    Some(MetricSpread {
        name,
        mean,
        min,
        max,
        values,
    })
}

impl SeedsReport {
    /// The summary as Markdown: one row per seed with 95% intervals, then each metric's
    /// mean, min and max.
    pub fn markdown(&self) -> String {
        let pct = |g: &GroupResult| {
            format!(
                "{:.0}% ({:.0}-{:.0})",
                100.0 * g.success_rate,
                100.0 * g.success_ci95[0],
                100.0 * g.success_ci95[1]
            )
        };
        let mut s = String::from(
            "| seed | head-on | hidden | overall | 50-60% occlusion | wall time |\n|---|---|---|---|---|---|\n",
        );
        for r in &self.runs {
            s.push_str(&format!(
                "| {} | {} | {} | {} | {} | {:.1} min |\n",
                r.seed,
                pct(&r.head_on),
                pct(&r.hidden),
                pct(&r.overall),
                r.occlusion_50_60.as_ref().map_or("-".into(), pct),
                r.seconds / 60.0
            ));
        }
        s.push_str("\n(success rates with their 95% Wilson intervals)\n\n| metric | mean | min | max |\n|---|---|---|---|\n");
        for m in &self.metrics {
            s.push_str(&format!(
                "| {} | {:.4} | {:.4} | {:.4} |\n",
                m.name, m.mean, m.min, m.max
            ));
        }
        s
    }

    /// The spread of metric `name`, if every run has it.
    pub fn metric(&self, name: &str) -> Option<&MetricSpread> {
        self.metrics.iter().find(|m| m.name == name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::orchard::eval::EvalReport;
    use crate::orchard::student::HeldOut;

    fn report(hidden: usize, seconds: f64) -> TrainReport {
        let g = |k: usize| GroupResult {
            episodes: 100,
            successes: k,
            success_rate: k as f64 / 100.0,
            success_ci95: aviary_proto::metrics::wilson_interval(k, 100),
            ..GroupResult::default()
        };
        TrainReport {
            teacher_episodes: 10,
            teacher_successes: 9,
            samples: 100,
            dagger_rounds: 2,
            segmenter_iou: Some(0.9),
            held_out: HeldOut::default(),
            eval: EvalReport {
                head_on: g(90),
                hidden: g(hidden),
                overall: g((90 + hidden) / 2),
                ..EvalReport::default()
            },
            steps: 10,
            seconds,
        }
    }

    #[test]
    fn spreads_are_hand_computed_means_and_extremes() {
        let reports: Vec<_> = [(1, 70, 600.0), (2, 80, 900.0), (3, 78, 750.0)]
            .into_iter()
            .map(|(s, h, t)| (s, PathBuf::from(format!("seed-{s}")), report(h, t)))
            .collect();
        let sum = summarize(&reports);
        assert_eq!(sum.seeds, vec![1, 2, 3]);
        let hidden = sum
            .metric("eval/success_hidden")
            .map(|m| (m.mean, m.min, m.max));
        let (mean, min, max) = hidden.unwrap_or_default();
        assert!((mean - 0.76).abs() < 1e-12 && min == 0.70 && max == 0.80);
        let wall = sum
            .metric("wall_seconds")
            .map(|m| m.mean)
            .unwrap_or_default();
        assert!((wall - 750.0).abs() < 1e-9);
        assert_eq!(sum.runs[1].hidden.successes, 80);
        let md = sum.markdown();
        assert!(md.contains("| 2 | 90% (83-94) | 80% (71-87) |"), "{md}");
        assert!(
            md.contains("| eval/success_hidden | 0.7600 | 0.7000 | 0.8000 |"),
            "{md}"
        );
    }
}
