//! Closed-loop evaluation by scenario (head-on, hidden, overall), by start occlusion (head-on
//! episodes in 10% bins from 0 to 60%), and without fruit (angular coverage around the tree:
//! the emergent search).

use aviary_proto::Action;
use aviary_proto::{EpisodeSpec, EpisodeSummary, OrchardScenario, Outcome};
use aviary_sim::episode::vision::{BatchImagePolicy, ImageEpisodes, VisionConfig};
use aviary_sim::episode::{Command, Episode, Task};
use aviary_sim::render::Frame;
use aviary_sim::render::Renderer;
use serde::{Deserialize, Serialize};

use crate::LearnError;

use super::config::EvalConfig;
use super::teacher_data::{fruit_id, fruit_visible, orchard_spec, sim_err};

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
    /// Why the other episodes failed.
    #[serde(default)]
    pub failures: Failures,
}

/// The failed episodes of a group by what went wrong, judged from the rendered frames
/// (whether the fruit ever showed) and the policy's last command.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Failures {
    /// Crashed into a tree or the ground.
    pub crashed: usize,
    /// Left the work area.
    pub left_area: usize,
    /// The fruit never showed in a single frame: the search did not find it.
    pub never_visible: usize,
    /// Seen, then still yawing in place (the empty-mask failsafe) when time ran out.
    pub searching_at_end: usize,
    /// Seen, then in the large-mask failsafe (hovering or backing away) when time ran out:
    /// close, but not at the pre-grasp pose.
    pub hovering_at_end: usize,
    /// Seen, and the network still flying when time ran out (a slow or wrong approach).
    pub flying_at_end: usize,
}

/// What an episode's policy did, as [`Failures`] and [`EpisodeResult`] need it.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Watched {
    /// Whether the fruit showed in any frame.
    pub fruit_shown: bool,
    /// The kind of the last command.
    pub last: CommandKind,
    /// The closest the drone came to the pre-grasp position at a frame, metres (`None`
    /// without fruit).
    pub closest_goal_m: Option<f64>,
    /// Distance to the pre-grasp position when the policy first turned in place after
    /// flying, metres: where the fruit was lost.
    pub lost_at_goal_m: Option<f64>,
    /// Frames the policy spent turning in place.
    pub search_frames: u32,
    /// Of those, frames in which the fruit showed (so the policy's mask missed it).
    pub search_frames_in_view: u32,
}

impl Watched {
    /// Takes in one frame: whether the fruit shows in it, the episode's distance to the
    /// pre-grasp position (metres) and the policy's command.
    pub(super) fn see(&mut self, shown: bool, goal_m: Option<f64>, command: CommandKind) {
        self.fruit_shown |= shown;
        if let Some(d) = goal_m {
            self.closest_goal_m = Some(self.closest_goal_m.map_or(d, |c| c.min(d)));
        }
        if command == CommandKind::YawInPlace {
            self.search_frames += 1;
            self.search_frames_in_view += u32::from(shown);
            if self.last == CommandKind::Fly && self.lost_at_goal_m.is_none() && self.fruit_shown {
                self.lost_at_goal_m = goal_m;
            }
        }
        self.last = command;
    }
}

/// Distance from the drone to its pre-grasp position, metres (`None` without fruit).
pub(super) fn goal_distance(ep: &Episode) -> Option<f64> {
    match ep.task() {
        Task::Orchard(o) => o
            .orchard
            .pre_grasp
            .map(|pg| (ep.quadrotor().state().position - pg.position).length()),
        Task::Arena(_) => None,
    }
}

/// A command's kind, recognised from its shape.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum CommandKind {
    /// Hover in place, or a single straight step back (the large-mask failsafe).
    Hover,
    /// A single yaw increment, still or backing away (the empty-mask search).
    YawInPlace,
    /// Anything else (the network's waypoints, an expert's reference).
    #[default]
    Fly,
}

impl CommandKind {
    /// The kind of `c`.
    pub fn of(c: &Command) -> Self {
        match c {
            Command::Action(Action::Hover) => Self::Hover,
            Command::Action(Action::Waypoints { increments, .. })
                if increments.len() == 1
                    && increments[0].dx < 0.0
                    && increments[0].dy == 0.0
                    && increments[0].dz == 0.0
                    && increments[0].dyaw == 0.0 =>
            {
                Self::Hover
            }
            Command::Action(Action::Waypoints { increments, .. })
                if increments.len() == 1
                    && increments[0].dx <= 0.0
                    && increments[0].dy == 0.0
                    && increments[0].dz == 0.0
                    && increments[0].dyaw != 0.0 =>
            {
                Self::YawInPlace
            }
            _ => Self::Fly,
        }
    }
}

/// Wraps a policy to watch what its episodes see and do.
struct Watcher<'a> {
    inner: &'a mut dyn BatchImagePolicy,
    watched: Vec<Watched>,
}

impl BatchImagePolicy for Watcher<'_> {
    fn act_batch(
        &mut self,
        ids: &[usize],
        episodes: &[&Episode],
        frames: &[Frame],
    ) -> Vec<Command> {
        let commands = self.inner.act_batch(ids, episodes, frames);
        for (((&i, ep), f), c) in ids.iter().zip(episodes).zip(frames).zip(&commands) {
            if let Some(w) = self.watched.get_mut(i) {
                w.see(
                    fruit_visible(f, fruit_id(ep)),
                    goal_distance(ep),
                    CommandKind::of(c),
                );
            }
        }
        commands
    }
}

/// Why one episode failed: the names of [`Failures`]' fields.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FailureKind {
    /// See [`Failures::crashed`].
    Crashed,
    /// See [`Failures::left_area`].
    LeftArea,
    /// See [`Failures::never_visible`].
    NeverVisible,
    /// See [`Failures::searching_at_end`].
    SearchingAtEnd,
    /// See [`Failures::hovering_at_end`].
    HoveringAtEnd,
    /// See [`Failures::flying_at_end`].
    FlyingAtEnd,
}

/// Why an episode failed; `None` when it succeeded.
pub fn failure_kind(s: &EpisodeSummary, w: &Watched) -> Option<FailureKind> {
    if s.success {
        return None;
    }
    Some(match s.outcome {
        Outcome::Crash => FailureKind::Crashed,
        Outcome::LeftPath => FailureKind::LeftArea,
        _ if !w.fruit_shown => FailureKind::NeverVisible,
        _ => match w.last {
            CommandKind::YawInPlace => FailureKind::SearchingAtEnd,
            CommandKind::Hover => FailureKind::HoveringAtEnd,
            CommandKind::Fly => FailureKind::FlyingAtEnd,
        },
    })
}

fn failures(flown: &[(EpisodeSummary, Watched)]) -> Failures {
    let mut f = Failures::default();
    for kind in flown.iter().filter_map(|(s, w)| failure_kind(s, w)) {
        *match kind {
            FailureKind::Crashed => &mut f.crashed,
            FailureKind::LeftArea => &mut f.left_area,
            FailureKind::NeverVisible => &mut f.never_visible,
            FailureKind::SearchingAtEnd => &mut f.searching_at_end,
            FailureKind::HoveringAtEnd => &mut f.hovering_at_end,
            FailureKind::FlyingAtEnd => &mut f.flying_at_end,
        } += 1;
    }
    f
}

/// One evaluated episode (a line of `aviary eval orchard --episodes-out FILE`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeResult {
    /// The group it was flown in: `head_on`, `hidden`, `occlusion` or `no_fruit`.
    pub group: String,
    /// Its seed (`aviary eval` and the web UI replay it from the seed and scenario).
    pub seed: u64,
    /// Why it ended.
    pub outcome: Outcome,
    /// Whether it reached the pre-grasp pose.
    pub success: bool,
    /// Why it failed (`None` on success and without fruit).
    pub failure: Option<FailureKind>,
    /// Sim time at the end, seconds.
    pub sim_time_s: f64,
    /// Fraction of the fruit hidden from the start viewpoint, 0..1.
    pub occlusion: Option<f64>,
    /// Distance from the final position to the pre-grasp position, metres.
    pub goal_distance_m: Option<f64>,
    /// The closest the drone came to the pre-grasp position at a frame, metres.
    pub closest_goal_m: Option<f64>,
    /// Distance to the pre-grasp position when the policy first turned in place after
    /// flying (where the fruit was lost), metres.
    pub lost_at_goal_m: Option<f64>,
    /// Frames spent turning in place (the empty-mask search).
    pub search_frames: u32,
    /// Of those, frames in which the fruit showed (the policy's segmenter missed it).
    pub search_frames_in_view: u32,
}

fn episode_results(group: &str, flown: &[(EpisodeSummary, Watched)]) -> Vec<EpisodeResult> {
    flown
        .iter()
        .map(|(s, w)| EpisodeResult {
            group: group.to_string(),
            seed: s.seed,
            outcome: s.outcome,
            success: s.success,
            failure: s.goal.and(failure_kind(s, w)),
            sim_time_s: s.sim_time_s,
            occlusion: s.occlusion,
            goal_distance_m: s.goal_distance_m,
            closest_goal_m: w.closest_goal_m,
            lost_at_goal_m: w.lost_at_goal_m,
            search_frames: w.search_frames,
            search_frames_in_view: w.search_frames_in_view,
        })
        .collect()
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
    /// Wall time of the evaluation, seconds (left out of a training run's `report.json`).
    #[serde(default)]
    pub seconds: f64,
    /// Every episode, in the order flown (written by `--episodes-out`, not in the report).
    #[serde(skip)]
    pub episodes: Vec<EpisodeResult>,
}

fn group(flown: &[(EpisodeSummary, Watched)]) -> GroupResult {
    let sums: Vec<&EpisodeSummary> = flown.iter().map(|(s, _)| s).collect();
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
        failures: failures(flown),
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
    Ok(fly_watched(renderer, specs, vision, batch, make)?
        .into_iter()
        .map(|(s, _)| s)
        .collect())
}

/// Like [`fly`], with what each episode saw and did.
pub fn fly_watched(
    renderer: &mut Renderer,
    specs: &[EpisodeSpec],
    vision: &VisionConfig,
    batch: usize,
    make: &mut PolicyFactory<'_>,
) -> Result<Vec<(EpisodeSummary, Watched)>, LearnError> {
    fly_batches(renderer, specs, vision, batch, make, |ep, w| {
        (ep.summary(), w)
    })
}

/// Like [`fly`], but returns every episode's full record (trajectory, actions, objects).
pub fn fly_records(
    renderer: &mut Renderer,
    specs: &[EpisodeSpec],
    vision: &VisionConfig,
    batch: usize,
    make: &mut PolicyFactory<'_>,
) -> Result<Vec<aviary_proto::EpisodeRecord>, LearnError> {
    fly_batches(renderer, specs, vision, batch, make, |ep, _| ep.record())
}

/// Flies `specs` in batches of `batch`, a fresh policy from `make` per batch, watched;
/// `take` keeps what the caller needs of each finished episode.
fn fly_batches<T>(
    renderer: &mut Renderer,
    specs: &[EpisodeSpec],
    vision: &VisionConfig,
    batch: usize,
    make: &mut PolicyFactory<'_>,
    mut take: impl FnMut(&Episode, Watched) -> T,
) -> Result<Vec<T>, LearnError> {
    let mut out = Vec::with_capacity(specs.len());
    for chunk in specs.chunks(batch.max(1)) {
        let mut eps = ImageEpisodes::new(chunk, vision.clone()).map_err(sim_err)?;
        let mut policy = make(chunk.len())?;
        let mut watcher = Watcher {
            inner: policy.as_mut(),
            watched: vec![Watched::default(); chunk.len()],
        };
        eps.run_batched(renderer, &mut watcher).map_err(sim_err)?;
        let watched = watcher.watched;
        out.extend(eps.episodes().iter().zip(watched).map(|(e, w)| take(e, w)));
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

/// The seed of evaluation episode `i` of `scenario` (each scenario's seeds in their own
/// range, far from the training seeds): what `aviary eval orchard` flies and lists.
pub fn eval_seed(scenario: OrchardScenario, i: u64) -> u64 {
    let offset = match scenario {
        OrchardScenario::HeadOn => 0,
        OrchardScenario::Hidden => 100_000,
        OrchardScenario::NoFruit => 200_000,
    };
    EVAL_SEED_BASE + offset + i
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
    let specs = |scenario, n: usize| -> Vec<EpisodeSpec> {
        (0..n as u64)
            .map(|i| orchard_spec(scenario, eval_seed(scenario, i)))
            .collect()
    };
    let head = fly_watched(
        renderer,
        &specs(OrchardScenario::HeadOn, cfg.head_on),
        vision,
        cfg.batch,
        make,
    )?;
    let hidden = fly_watched(
        renderer,
        &specs(OrchardScenario::Hidden, cfg.hidden),
        vision,
        cfg.batch,
        make,
    )?;
    let none = fly_watched(
        renderer,
        &specs(OrchardScenario::NoFruit, cfg.no_fruit),
        vision,
        cfg.batch,
        make,
    )?;
    let mut episodes = episode_results("head_on", &head);
    episodes.extend(episode_results("hidden", &hidden));
    episodes.extend(episode_results("no_fruit", &none));
    let none: Vec<EpisodeSummary> = none.into_iter().map(|(s, _)| s).collect();
    let mut occlusion_bins = Vec::new();
    if cfg.per_occlusion_bin > 0 {
        let seeds = occlusion_seeds(EVAL_SEED_BASE + 300_000, cfg.per_occlusion_bin)?;
        let all: Vec<EpisodeSpec> = seeds
            .iter()
            .flatten()
            .map(|&s| orchard_spec(OrchardScenario::HeadOn, s))
            .collect();
        let flown = fly_watched(renderer, &all, vision, cfg.batch, make)?;
        episodes.extend(episode_results("occlusion", &flown));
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
    let both: Vec<(EpisodeSummary, Watched)> = head.iter().chain(&hidden).cloned().collect();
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
        episodes,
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
        s.push_str("\n| failures | crashed | left the area | fruit never shown | yawing at the end | hovering at the end | flying at the end |\n|---|---|---|---|---|---|---|\n");
        for (name, g) in [("head-on", &self.head_on), ("hidden", &self.hidden)] {
            let f = &g.failures;
            s.push_str(&format!(
                "| {name} | {} | {} | {} | {} | {} | {} |\n",
                f.crashed,
                f.left_area,
                f.never_visible,
                f.searching_at_end,
                f.hovering_at_end,
                f.flying_at_end
            ));
        }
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

#[cfg(test)]
mod tests {
    use super::*;
    use aviary_proto::PoseIncrement;

    #[test]
    fn commands_are_recognised_by_shape() {
        let yaw = |dyaw: f64, dx: f64| {
            Command::Action(Action::Waypoints {
                increments: vec![PoseIncrement {
                    dx,
                    dyaw,
                    ..PoseIncrement::default()
                }],
                period_s: 0.5,
            })
        };
        assert_eq!(CommandKind::of(&yaw(0.17, 0.0)), CommandKind::YawInPlace);
        assert_eq!(CommandKind::of(&yaw(0.17, 0.1)), CommandKind::Fly);
        assert_eq!(CommandKind::of(&yaw(-0.17, -0.05)), CommandKind::YawInPlace);
        assert_eq!(CommandKind::of(&yaw(0.0, 0.0)), CommandKind::Fly);
        assert_eq!(CommandKind::of(&yaw(0.0, -0.1)), CommandKind::Hover);
        assert_eq!(
            CommandKind::of(&Command::Action(Action::Hover)),
            CommandKind::Hover
        );
    }

    #[test]
    fn watching_finds_the_closest_approach_and_where_the_fruit_was_lost() {
        let mut w = Watched::default();
        let frames = [
            (false, 3.0, CommandKind::Fly),
            (true, 2.0, CommandKind::Fly),
            (true, 0.5, CommandKind::Fly),
            (false, 0.6, CommandKind::YawInPlace),
            (false, 0.6, CommandKind::YawInPlace),
            (true, 0.4, CommandKind::Fly),
            (false, 0.7, CommandKind::YawInPlace),
        ];
        for (shown, d, c) in frames {
            w.see(shown, Some(d), c);
        }
        assert!(w.fruit_shown);
        assert_eq!(w.closest_goal_m, Some(0.4));
        assert_eq!(w.lost_at_goal_m, Some(0.6), "the first loss counts");
        assert_eq!(w.search_frames, 3);
        assert_eq!(w.search_frames_in_view, 0);
        w.see(true, Some(0.7), CommandKind::YawInPlace);
        assert_eq!((w.search_frames, w.search_frames_in_view), (4, 1));
        assert_eq!(w.last, CommandKind::YawInPlace);
    }

    #[test]
    fn failures_are_counted_by_cause() -> Result<(), aviary_sim::SimError> {
        let base = Episode::new(&orchard_spec(OrchardScenario::Hidden, 3))?.summary();
        let ended = |outcome: Outcome| EpisodeSummary {
            outcome,
            success: outcome == Outcome::Success,
            ..base.clone()
        };
        let seen = |last: CommandKind| Watched {
            fruit_shown: true,
            last,
            ..Watched::default()
        };
        let flown = vec![
            (ended(Outcome::Success), seen(CommandKind::Fly)),
            (ended(Outcome::Crash), seen(CommandKind::Fly)),
            (ended(Outcome::LeftPath), Watched::default()),
            (ended(Outcome::Timeout), Watched::default()),
            (ended(Outcome::Timeout), seen(CommandKind::YawInPlace)),
            (ended(Outcome::Timeout), seen(CommandKind::YawInPlace)),
            (ended(Outcome::Timeout), seen(CommandKind::Hover)),
            (ended(Outcome::Timeout), seen(CommandKind::Fly)),
        ];
        let g = group(&flown);
        assert_eq!((g.episodes, g.successes, g.crashes), (8, 1, 1));
        assert_eq!(
            g.failures,
            Failures {
                crashed: 1,
                left_area: 1,
                never_visible: 1,
                searching_at_end: 2,
                hovering_at_end: 1,
                flying_at_end: 1,
            }
        );
        Ok(())
    }
}
