//! Closed-loop evaluation of instruction following (REFERENCE.md A): rendered episodes flown
//! by a policy (PVN2, the carrot oracle as the upper bound, or the instruction-blind average
//! baseline), scored with drif's metrics — success (stopping within 10% of the world width
//! of the goal), EMD, nEMD, SEMD and stop distance — overall, split by whether the goal was
//! visible from the start, and by the number of instruction segments.

use std::collections::BTreeMap;

use aviary_proto::metrics::{EpisodeMetrics, MetricsAggregate, wilson_interval};
use aviary_proto::{
    Action, EpisodeSpec, Outcome, PolicySpec, VelocityCommand, WorldKind, WorldSpec,
};
use aviary_sim::episode::vision::{BatchImagePolicy, ImageEpisodes, VisionConfig};
use aviary_sim::episode::{Command, Episode, ExpertPolicy, Policy, Task};
use aviary_sim::instructions::InstructionSet;
use aviary_sim::math::DVec2;
use aviary_sim::metrics::{episode_metrics, summarise};
use aviary_sim::quadrotor::QuadrotorParams;
use aviary_sim::render::{Frame, Renderer};
use serde::{Deserialize, Serialize};

use crate::LearnError;

use super::config::Pvn2TrainConfig;
use super::oracle_data::oracle_specs_in;
use aviary_proto::world::{LandmarkSet, StartHeading};

fn sim_err(e: impl std::fmt::Display) -> LearnError {
    LearnError::Sim(e.to_string())
}

/// First seed of the evaluation episodes: the same for every run (so runs compare), far from
/// the training seeds (`seed * 1e6 + i`) and the held-out ones (`seed * 1e6 + 5e5 + i`).
pub const EVAL_SEED_BASE: u64 = 1 << 40;

/// The evaluation episodes of a run: `n` generated held-out instructions of its evaluation
/// task (`eval.start_heading`).
pub fn eval_set(cfg: &Pvn2TrainConfig, n: usize) -> EvalSet {
    eval_set_with(cfg, n, cfg.eval.start_heading)
}

/// [`eval_set`] with the drone starting as `heading` says.
pub fn eval_set_with(cfg: &Pvn2TrainConfig, n: usize, heading: StartHeading) -> EvalSet {
    EvalSet::Generated {
        world: cfg.world,
        landmarks: cfg.eval.landmarks,
        start_heading: heading,
        first_seed: EVAL_SEED_BASE,
        episodes: n,
    }
}

/// The episodes an evaluation flies.
#[derive(Debug, Clone)]
pub enum EvalSet {
    /// Generated layouts and instructions: `episodes` seeds from `first_seed` in `world`.
    Generated {
        /// The arena family.
        world: WorldKind,
        /// Which objects the arenas hold.
        landmarks: LandmarkSet,
        /// Which way the drone faces at the start.
        start_heading: StartHeading,
        /// First episode seed.
        first_seed: u64,
        /// Episodes.
        episodes: usize,
    },
    /// Exactly the instructions of a file (layouts, texts, ground-truth paths), as
    /// `aviary instructions` writes them; at most `limit` of them.
    File {
        /// The instructions.
        set: InstructionSet,
        /// At most this many (all when `None`).
        limit: Option<usize>,
    },
}

/// One episode to fly, with its segment count.
pub struct EvalCase {
    /// The episode, not yet flown.
    pub episode: Episode,
    /// Instruction segments merged into its instruction.
    pub segments: usize,
}

impl EvalSet {
    /// Number of episodes.
    pub fn len(&self) -> usize {
        match self {
            EvalSet::Generated { episodes, .. } => *episodes,
            EvalSet::File { set, limit } => {
                limit.map_or(set.instructions.len(), |l| l.min(set.instructions.len()))
            }
        }
    }

    /// Whether there is nothing to fly.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The episodes `range` of the set.
    pub fn cases(&self, range: std::ops::Range<usize>) -> Result<Vec<EvalCase>, LearnError> {
        let range = range.start.min(self.len())..range.end.min(self.len());
        match self {
            EvalSet::Generated {
                world,
                landmarks,
                start_heading,
                first_seed,
                ..
            } => oracle_specs_in(
                *world,
                *landmarks,
                *start_heading,
                first_seed + range.start as u64,
                range.len(),
            )
            .iter()
            .map(|spec| {
                let episode = Episode::new(spec).map_err(sim_err)?;
                let segments = match episode.task() {
                    Task::Arena(a) => a.instruction.segments.len().max(1),
                    Task::Orchard(_) => 1,
                };
                Ok(EvalCase { episode, segments })
            })
            .collect(),
            EvalSet::File { set, .. } => range
                .map(|i| {
                    let r = &set.instructions[i];
                    let spec =
                        EpisodeSpec::new(WorldSpec::preset(r.world), i as u64, PolicySpec::Expert);
                    let arena = r.arena().map_err(sim_err)?;
                    let task = Task::arena(arena, r.instruction());
                    let episode = Episode::with_task(&spec, task, QuadrotorParams::default())
                        .map_err(sim_err)?;
                    Ok(EvalCase {
                        episode,
                        segments: r.segments.len().max(1),
                    })
                })
                .collect(),
        }
    }
}

/// The carrot planner (drif's oracle) as a batch policy.
pub struct OraclePolicy {
    experts: Vec<ExpertPolicy>,
}

impl OraclePolicy {
    /// The oracle for a batch of `n` episodes.
    pub fn new(n: usize) -> Self {
        Self {
            experts: (0..n).map(|_| ExpertPolicy::new()).collect(),
        }
    }
}

impl BatchImagePolicy for OraclePolicy {
    fn act_batch(&mut self, ids: &[usize], episodes: &[&Episode], _: &[Frame]) -> Vec<Command> {
        ids.iter()
            .zip(episodes)
            .map(|(&i, ep)| match self.experts.get_mut(i) {
                Some(x) => x.act(ep),
                None => Command::Action(Action::Velocity(VelocityCommand {
                    v_forward: 0.0,
                    yaw_rate: 0.0,
                    stop: true,
                })),
            })
            .collect()
    }
}

/// Metrics of one group of episodes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct GroupMetrics {
    /// Episodes flown.
    pub episodes: usize,
    /// Share that stopped within 10% of the world width of the goal.
    pub success_rate: f64,
    /// The success rate's 95% Wilson interval, `[low, high]`.
    #[serde(default)]
    pub success_ci95: [f64; 2],
    /// Mean earth mover's distance between flown and ground-truth paths, metres.
    pub emd_m: f64,
    /// Mean EMD normalised by the start point's EMD.
    pub nemd: f64,
    /// Mean success-weighted EMD score.
    pub semd: f64,
    /// Mean stop distance, metres.
    pub stop_distance_mean_m: f64,
    /// Median stop distance, metres.
    pub stop_distance_median_m: f64,
}

impl From<MetricsAggregate> for GroupMetrics {
    fn from(a: MetricsAggregate) -> Self {
        Self {
            episodes: a.n,
            success_rate: a.success_rate,
            success_ci95: wilson_interval((a.success_rate * a.n as f64).round() as usize, a.n),
            emd_m: a.mean_emd,
            nemd: a.mean_nemd,
            semd: a.mean_semd,
            stop_distance_mean_m: a.mean_stop_distance,
            stop_distance_median_m: a.median_stop_distance,
        }
    }
}

/// One flown episode's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeResult {
    /// Episode seed (for a file, the instruction's index).
    pub seed: u64,
    /// The instruction.
    pub instruction: String,
    /// Its segment count.
    pub segments: usize,
    /// Whether the goal was visible from the start.
    pub goal_visible: bool,
    /// How the episode ended (`success`, `missed`: stopped away from the goal, `timeout`,
    /// `left-path`, `crash`); absent in reports written before it was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub outcome: Option<Outcome>,
    /// Its metrics.
    pub metrics: EpisodeMetrics,
}

impl EpisodeResult {
    /// Why a failed episode failed (`None` for a success): `stopped-away` (the policy stopped
    /// outside the success radius), `timeout` (still flying at the action limit, away from
    /// the goal), `left-path`, `crash`, or `unknown` for a result without its outcome.
    pub fn failure(&self) -> Option<&'static str> {
        if self.metrics.success {
            return None;
        }
        Some(match self.outcome {
            Some(Outcome::Missed) => "stopped-away",
            Some(Outcome::Timeout) => "timeout",
            Some(Outcome::LeftPath) => "left-path",
            Some(Outcome::Crash) => "crash",
            // A success outcome with the stop outside the radius cannot happen in an arena.
            Some(Outcome::Success) | None => "unknown",
        })
    }
}

/// Failed episodes by cause ([`EpisodeResult::failure`]).
fn failures<'a>(results: impl Iterator<Item = &'a EpisodeResult>) -> BTreeMap<String, usize> {
    let mut out = BTreeMap::new();
    for r in results {
        if let Some(f) = r.failure() {
            *out.entry(f.to_string()).or_insert(0) += 1;
        }
    }
    out
}

/// What `aviary eval pvn2 --json` prints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    /// Which policy flew (`student`, `oracle` or `baseline`).
    pub policy: String,
    /// The start heading of generated episodes (`along-path` or `random`); absent for an
    /// instruction file's episodes, whose start poses the file gives.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start_heading: Option<StartHeading>,
    /// All episodes.
    #[serde(flatten)]
    pub all: GroupMetrics,
    /// Episodes whose goal was visible from the start.
    pub goal_visible: GroupMetrics,
    /// Episodes whose goal was not visible from the start.
    pub goal_not_visible: GroupMetrics,
    /// By instruction segment count (`"1"`, `"2"`, ...).
    pub by_segments: BTreeMap<String, GroupMetrics>,
    /// Failed episodes by cause (`stopped-away`, `timeout`, `left-path`, `crash`).
    #[serde(default)]
    pub failures: BTreeMap<String, usize>,
    /// Failed episodes by cause, by instruction segment count.
    #[serde(default)]
    pub failures_by_segments: BTreeMap<String, BTreeMap<String, usize>>,
    /// Every episode.
    pub results: Vec<EpisodeResult>,
}

impl EvalReport {
    /// The report of `results` flown by `policy`.
    pub fn new(policy: &str, results: Vec<EpisodeResult>) -> Self {
        let metrics: Vec<EpisodeMetrics> = results.iter().map(|r| r.metrics).collect();
        let visible: Vec<bool> = results.iter().map(|r| r.goal_visible).collect();
        let s = summarise(&metrics, &visible);
        let mut by_segments = BTreeMap::new();
        let mut counts: Vec<usize> = results.iter().map(|r| r.segments).collect();
        counts.sort_unstable();
        counts.dedup();
        let mut failures_by_segments = BTreeMap::new();
        for k in counts {
            failures_by_segments.insert(
                k.to_string(),
                failures(results.iter().filter(|r| r.segments == k)),
            );
            let m: Vec<EpisodeMetrics> = results
                .iter()
                .filter(|r| r.segments == k)
                .map(|r| r.metrics)
                .collect();
            by_segments.insert(
                k.to_string(),
                summarise(&m, &vec![true; m.len()]).all.into(),
            );
        }
        Self {
            policy: policy.to_string(),
            start_heading: None,
            all: s.all.into(),
            goal_visible: s.goal_visible.into(),
            goal_not_visible: s.goal_not_visible.into(),
            by_segments,
            failures: failures(results.iter()),
            failures_by_segments,
            results,
        }
    }

    /// A Markdown table of the groups.
    pub fn markdown(&self) -> String {
        let name = match self.start_heading {
            Some(h) => format!("{} ({} start)", self.policy, h.as_str()),
            None => self.policy.clone(),
        };
        let mut out = format!(
            "| {name} | episodes | success (95% interval) | EMD (m) | nEMD | SEMD | stop dist. median (m) |\n|---|---|---|---|---|---|---|\n",
        );
        let mut row = |name: &str, g: &GroupMetrics| {
            out.push_str(&format!(
                "| {name} | {} | {:.1}% ({:.1}-{:.1}) | {:.3} | {:.3} | {:.3} | {:.3} |\n",
                g.episodes,
                100.0 * g.success_rate,
                100.0 * g.success_ci95[0],
                100.0 * g.success_ci95[1],
                g.emd_m,
                g.nemd,
                g.semd,
                g.stop_distance_median_m
            ));
        };
        row("all", &self.all);
        row("goal visible", &self.goal_visible);
        row("goal not visible", &self.goal_not_visible);
        for (k, g) in &self.by_segments {
            row(&format!("{k} segment(s)"), g);
        }
        if !self.failures.is_empty() {
            let causes: Vec<String> = self
                .failures
                .iter()
                .map(|(cause, n)| format!("{cause} {n}"))
                .collect();
            out.push_str(&format!("\nFailures by cause: {}.\n", causes.join(", ")));
        }
        out
    }
}

/// A maker of the policy for a batch of `n` episodes.
pub type PolicyFactory<'a> = dyn FnMut(usize) -> Result<Box<dyn BatchImagePolicy>, LearnError> + 'a;

/// Flies `episodes` as one rendered batch with `policy`; returns them flown.
pub fn fly(
    renderer: &mut Renderer,
    episodes: Vec<Episode>,
    vision: &VisionConfig,
    policy: &mut dyn BatchImagePolicy,
) -> Result<Vec<Episode>, LearnError> {
    let mut eps = ImageEpisodes::from_episodes(episodes, vision.clone());
    eps.run_batched(renderer, policy).map_err(sim_err)?;
    Ok(eps.into_episodes())
}

/// The result of a flown arena episode.
pub fn episode_result(ep: &Episode, segments: usize) -> Option<EpisodeResult> {
    let Task::Arena(a) = ep.task() else {
        return None;
    };
    let gt: Vec<DVec2> = a.instruction.path.clone();
    let mut flown = ep.flown_path();
    if flown.is_empty() {
        flown.push(a.instruction.start());
    }
    Some(EpisodeResult {
        seed: ep.spec().seed,
        instruction: a.instruction.text.clone(),
        segments,
        goal_visible: a.instruction.goal_visible_from_start(),
        outcome: ep.outcome(),
        metrics: episode_metrics(&flown, &gt, a.arena.config.size_m),
    })
}

/// Flies every episode of `set` in batches of `batch` with the policies `make` builds, and
/// reports them as `label`. `progress` hears the episodes done after each batch.
pub fn evaluate(
    renderer: &mut Renderer,
    set: &EvalSet,
    vision: &VisionConfig,
    batch: usize,
    label: &str,
    make: &mut PolicyFactory<'_>,
    progress: &mut dyn FnMut(usize),
) -> Result<EvalReport, LearnError> {
    let batch = batch.max(1);
    let mut results = Vec::with_capacity(set.len());
    let mut start = 0;
    while start < set.len() {
        let cases = set.cases(start..start + batch)?;
        let segments: Vec<usize> = cases.iter().map(|c| c.segments).collect();
        let episodes: Vec<Episode> = cases.into_iter().map(|c| c.episode).collect();
        let mut policy = make(episodes.len())?;
        let flown = fly(renderer, episodes, vision, policy.as_mut())?;
        results.extend(
            flown
                .iter()
                .zip(&segments)
                .filter_map(|(e, &k)| episode_result(e, k)),
        );
        start += batch;
        progress(results.len());
    }
    let mut report = EvalReport::new(label, results);
    if let EvalSet::Generated { start_heading, .. } = set {
        report.start_heading = Some(*start_heading);
    }
    Ok(report)
}
