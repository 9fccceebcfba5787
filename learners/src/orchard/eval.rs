//! Closed-loop evaluation by scenario (head-on, hidden, overall), by start occlusion (head-on
//! episodes in 10% bins from 0 to 60%), and without fruit (angular coverage around the tree:
//! the emergent search).

use aviary_proto::{EpisodeSpec, EpisodeSummary, OrchardScenario, Outcome};
use aviary_sim::episode::vision::{BatchImagePolicy, ImageEpisodes, VisionConfig};
use aviary_sim::episode::{Episode, Task};
use aviary_sim::render::Renderer;
use serde::{Deserialize, Serialize};

use crate::LearnError;

use super::config::EvalConfig;
use super::teacher_data::{orchard_spec, sim_err};

/// First seed of evaluation episodes (far from the training seeds, which start at
/// `seed * 1e6`).
pub const EVAL_SEED_BASE: u64 = 1 << 40;
/// Width of an occlusion bin.
pub const OCCLUSION_BIN: f64 = 0.1;
/// Occlusion bins (0-10% ... 50-60%).
pub const OCCLUSION_BINS: usize = 6;
/// Seeds scanned at most to fill the occlusion bins.
const MAX_SCAN: u64 = 20_000;

/// Results of one group of episodes.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct GroupResult {
    /// Episodes flown.
    pub episodes: usize,
    /// Episodes that reached the pre-grasp pose.
    pub successes: usize,
    /// `successes / episodes`.
    pub success_rate: f64,
    /// The success rate's 95% Wilson interval, `[low, high]`.
    #[serde(default)]
    pub success_ci95: [f64; 2],
    /// Episodes that crashed.
    pub crashes: usize,
    /// Mean sim time of the successful episodes, seconds.
    pub mean_success_time_s: Option<f64>,
}

/// One occlusion bin.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OcclusionBin {
    /// Lower edge (fraction of the fruit hidden at the start).
    pub from: f64,
    /// Upper edge.
    pub to: f64,
    /// Results in the bin.
    pub result: GroupResult,
}

/// Behaviour without fruit.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct NoFruitResult {
    /// Episodes flown.
    pub episodes: usize,
    /// Mean angle swept around the tree, radians (2 pi = a full circle).
    pub mean_coverage_rad: f64,
    /// Episodes that swept at least half a circle.
    pub half_circle_or_more: usize,
    /// Episodes that crashed.
    pub crashes: usize,
}

/// The evaluation report (`aviary eval orchard --json`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    /// Which policy flew.
    pub policy: String,
    /// Head-on episodes.
    pub head_on: GroupResult,
    /// Hidden episodes.
    pub hidden: GroupResult,
    /// Head-on and hidden together.
    pub overall: GroupResult,
    /// Head-on episodes by start occlusion.
    pub occlusion_bins: Vec<OcclusionBin>,
    /// Episodes without fruit.
    pub no_fruit: NoFruitResult,
    /// Held-out waypoint errors (+0.5, +1.0, +1.5 s), centimetres, where measured.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub waypoint_error_cm: Option<[f64; 3]>,
    /// Wall time of the evaluation, seconds.
    pub seconds: f64,
}

fn group(sums: &[EpisodeSummary]) -> GroupResult {
    let n = sums.len();
    let ok: Vec<f64> = sums
        .iter()
        .filter(|s| s.success)
        .map(|s| s.sim_time_s)
        .collect();
    GroupResult {
        episodes: n,
        successes: ok.len(),
        success_rate: if n == 0 {
            0.0
        } else {
            ok.len() as f64 / n as f64
        },
        success_ci95: aviary_proto::metrics::wilson_interval(ok.len(), n),
        crashes: sums.iter().filter(|s| s.outcome == Outcome::Crash).count(),
        mean_success_time_s: (!ok.is_empty()).then(|| ok.iter().sum::<f64>() / ok.len() as f64),
    }
}

/// Makes a fresh policy for a batch of `n` episodes.
pub type PolicyFactory<'a> = dyn FnMut(usize) -> Result<Box<dyn BatchImagePolicy>, LearnError> + 'a;

/// Flies `specs` in batches of `batch` with policies from `make`; returns the summaries.
pub fn fly(
    renderer: &mut Renderer,
    specs: &[EpisodeSpec],
    vision: &VisionConfig,
    batch: usize,
    make: &mut PolicyFactory<'_>,
) -> Result<Vec<EpisodeSummary>, LearnError> {
    let mut out = Vec::with_capacity(specs.len());
    for chunk in specs.chunks(batch.max(1)) {
        let mut eps = ImageEpisodes::new(chunk, vision.clone()).map_err(sim_err)?;
        let mut policy = make(chunk.len())?;
        eps.run_batched(renderer, policy.as_mut())
            .map_err(sim_err)?;
        out.extend(eps.episodes().iter().map(Episode::summary));
    }
    Ok(out)
}

/// Like [`fly`], but returns every episode's full record (trajectory, actions, objects).
pub fn fly_records(
    renderer: &mut Renderer,
    specs: &[EpisodeSpec],
    vision: &VisionConfig,
    batch: usize,
    make: &mut PolicyFactory<'_>,
) -> Result<Vec<aviary_proto::EpisodeRecord>, LearnError> {
    let mut out = Vec::with_capacity(specs.len());
    for chunk in specs.chunks(batch.max(1)) {
        let mut eps = ImageEpisodes::new(chunk, vision.clone()).map_err(sim_err)?;
        let mut policy = make(chunk.len())?;
        eps.run_batched(renderer, policy.as_mut())
            .map_err(sim_err)?;
        out.extend(eps.episodes().iter().map(Episode::record));
    }
    Ok(out)
}

fn start_occlusion(ep: &Episode) -> Option<f64> {
    match ep.task() {
        Task::Orchard(o) => o.orchard.occlusion.map(|occ| occ.fraction),
        Task::Arena(_) => None,
    }
}

/// Head-on seeds filling every occlusion bin with `per_bin` episodes (scanning seeds upward
/// from `base`; a bin that stays short after the scan limit is reported with what it has).
pub fn occlusion_seeds(base: u64, per_bin: usize) -> Result<Vec<Vec<u64>>, LearnError> {
    let mut bins = vec![Vec::new(); OCCLUSION_BINS];
    let mut seed = base;
    while bins.iter().any(|b| b.len() < per_bin) && seed < base + MAX_SCAN {
        let ep = Episode::new(&orchard_spec(OrchardScenario::HeadOn, seed)).map_err(sim_err)?;
        if let Some(f) = start_occlusion(&ep) {
            let b = ((f / OCCLUSION_BIN).floor().max(0.0) as usize).min(OCCLUSION_BINS - 1);
            if bins[b].len() < per_bin {
                bins[b].push(seed);
            }
        }
        seed += 1;
    }
    Ok(bins)
}

/// Runs the whole evaluation of the policies `make` builds.
pub fn evaluate(
    renderer: &mut Renderer,
    cfg: &EvalConfig,
    vision: &VisionConfig,
    label: &str,
    make: &mut PolicyFactory<'_>,
) -> Result<EvalReport, LearnError> {
    let t0 = std::time::Instant::now();
    let specs = |scenario, offset: u64, n: usize| -> Vec<EpisodeSpec> {
        (0..n as u64)
            .map(|i| orchard_spec(scenario, EVAL_SEED_BASE + offset + i))
            .collect()
    };
    let head = fly(
        renderer,
        &specs(OrchardScenario::HeadOn, 0, cfg.head_on),
        vision,
        cfg.batch,
        make,
    )?;
    let hidden = fly(
        renderer,
        &specs(OrchardScenario::Hidden, 100_000, cfg.hidden),
        vision,
        cfg.batch,
        make,
    )?;
    let none = fly(
        renderer,
        &specs(OrchardScenario::NoFruit, 200_000, cfg.no_fruit),
        vision,
        cfg.batch,
        make,
    )?;
    let mut occlusion_bins = Vec::new();
    if cfg.per_occlusion_bin > 0 {
        let seeds = occlusion_seeds(EVAL_SEED_BASE + 300_000, cfg.per_occlusion_bin)?;
        let all: Vec<EpisodeSpec> = seeds
            .iter()
            .flatten()
            .map(|&s| orchard_spec(OrchardScenario::HeadOn, s))
            .collect();
        let flown = fly(renderer, &all, vision, cfg.batch, make)?;
        let mut at = 0;
        for (b, s) in seeds.iter().enumerate() {
            occlusion_bins.push(OcclusionBin {
                from: b as f64 * OCCLUSION_BIN,
                to: (b + 1) as f64 * OCCLUSION_BIN,
                result: group(&flown[at..at + s.len()]),
            });
            at += s.len();
        }
    }
    let both: Vec<EpisodeSummary> = head.iter().chain(&hidden).cloned().collect();
    let cov: Vec<f64> = none.iter().filter_map(|e| e.angular_coverage_rad).collect();
    Ok(EvalReport {
        policy: label.to_string(),
        head_on: group(&head),
        hidden: group(&hidden),
        overall: group(&both),
        occlusion_bins,
        no_fruit: NoFruitResult {
            episodes: none.len(),
            mean_coverage_rad: if cov.is_empty() {
                0.0
            } else {
                cov.iter().sum::<f64>() / cov.len() as f64
            },
            half_circle_or_more: cov.iter().filter(|&&c| c >= std::f64::consts::PI).count(),
            crashes: none.iter().filter(|e| e.outcome == Outcome::Crash).count(),
        },
        waypoint_error_cm: None,
        seconds: t0.elapsed().as_secs_f64(),
    })
}

impl EvalReport {
    /// The report as Markdown tables (for `BENCHMARKS.md` and the terminal).
    pub fn markdown(&self) -> String {
        let pct = |g: &GroupResult| {
            format!(
                "{:.1}% ({}/{}; 95% {:.1}-{:.1})",
                100.0 * g.success_rate,
                g.successes,
                g.episodes,
                100.0 * g.success_ci95[0],
                100.0 * g.success_ci95[1]
            )
        };
        let mut s = format!(
            "policy: {}\n\n| scenario | success | crashes |\n|---|---|---|\n| head-on | {} | {} |\n| hidden | {} | {} |\n| overall | {} | {} |\n",
            self.policy,
            pct(&self.head_on),
            self.head_on.crashes,
            pct(&self.hidden),
            self.hidden.crashes,
            pct(&self.overall),
            self.overall.crashes
        );
        if !self.occlusion_bins.is_empty() {
            s.push_str("\n| start occlusion | success |\n|---|---|\n");
            for b in &self.occlusion_bins {
                s.push_str(&format!(
                    "| {:.0}-{:.0}% | {} |\n",
                    100.0 * b.from,
                    100.0 * b.to,
                    pct(&b.result)
                ));
            }
        }
        s.push_str(&format!(
            "\nno fruit: {} episodes, mean coverage {:.2} rad ({:.0} deg), {} swept half a circle or more, {} crashes\n",
            self.no_fruit.episodes,
            self.no_fruit.mean_coverage_rad,
            self.no_fruit.mean_coverage_rad.to_degrees(),
            self.no_fruit.half_circle_or_more,
            self.no_fruit.crashes
        ));
        if let Some(e) = self.waypoint_error_cm {
            s.push_str(&format!(
                "held-out waypoint error: {:.1} / {:.1} / {:.1} cm\n",
                e[0], e[1], e[2]
            ));
        }
        s
    }
}
