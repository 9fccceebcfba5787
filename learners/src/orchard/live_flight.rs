//! One orchard flight watched decision by decision (the server's live flights): the episode
//! of a scenario and seed, built as `aviary eval orchard` builds it, flown by the same
//! rendered-episode loop with the trained student and its failsafes. The watcher sees each
//! decision with the U-Net's mask and may end the flight before the drone carries it out.

use aviary_proto::{Action, EpisodeSpec, OrchardScenario, Outcome, Pose, VelocityCommand};
use aviary_sim::episode::vision::{BatchImagePolicy, ImageEpisodes, VisionConfig};
use aviary_sim::episode::{Command, Episode};
use aviary_sim::render::{Frame, Renderer};

use super::eval::{CommandKind, Watched, eval_seed, goal_distance};
use super::policy::{Decision as Rule, StudentPolicy};
use super::teacher_data::{fruit_id, fruit_visible, orchard_spec, sim_err};
use crate::LearnError;
pub use crate::flight_watch::Watch;

/// What an orchard flight flies: one episode of a scenario.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OrchardFlightPlan {
    /// The scenario (head-on, hidden, no fruit).
    pub scenario: OrchardScenario,
    /// The episode's seed: tree, fruit and start.
    pub seed: u64,
}

impl OrchardFlightPlan {
    /// Episode `seed` of `scenario`; without a seed, the scenario's first evaluation episode
    /// (the first one `aviary eval orchard` flies).
    pub fn new(scenario: OrchardScenario, seed: Option<u64>) -> Self {
        Self {
            scenario,
            seed: seed.unwrap_or_else(|| eval_seed(scenario, 0)),
        }
    }

    /// The episode, as the evaluation builds it.
    pub fn spec(&self) -> EpisodeSpec {
        orchard_spec(self.scenario, self.seed)
    }

    /// Where the drone starts (world ENU).
    pub fn start(&self) -> Result<Pose, LearnError> {
        Ok(Episode::new(&self.spec()).map_err(sim_err)?.pose())
    }
}

/// The name of a decision's rule, as flights report it.
pub fn rule_name(rule: Rule) -> &'static str {
    match rule {
        Rule::Network => "network",
        Rule::Hold => "hold",
        Rule::Search => "search",
        Rule::Hover => "hover",
    }
}

/// One decision of a watched orchard flight, before the drone carries it out.
pub struct OrchardDecision<'a> {
    /// Decision number, from 0.
    pub index: usize,
    /// The episode as it was when deciding (pose, sim time).
    pub episode: &'a Episode,
    /// What the camera saw.
    pub frame: &'a Frame,
    /// The command the student chose.
    pub command: &'a Command,
    /// Which rule chose it (the network, or one of the failsafes).
    pub rule: Rule,
    /// The U-Net's fruit mask, one byte per pixel of the frame (non-zero: fruit).
    pub mask: &'a [u8],
}

/// The command that ends a flight where the drone is (an orchard episode ends on a stop).
fn stop() -> Command {
    Command::Action(Action::Velocity(VelocityCommand {
        v_forward: 0.0,
        yaw_rate: 0.0,
        stop: true,
    }))
}

struct Watching<'a, 'w> {
    policy: &'a mut StudentPolicy,
    watch: &'a mut (dyn FnMut(&OrchardDecision<'_>) -> Watch + 'w),
    index: usize,
    cancelled: bool,
    watched: Watched,
    error: Option<LearnError>,
}

impl BatchImagePolicy for Watching<'_, '_> {
    fn act_batch(
        &mut self,
        ids: &[usize],
        episodes: &[&Episode],
        frames: &[Frame],
    ) -> Vec<Command> {
        let commands = self.policy.act_batch(ids, episodes, frames);
        if let Some(e) = self.policy.error.take() {
            // The networks failed: end the flight and report why.
            self.error = Some(e);
            return ids.iter().map(|_| stop()).collect();
        }
        let mut out = Vec::with_capacity(commands.len());
        for (k, command) in commands.into_iter().enumerate() {
            let (Some(episode), Some(frame)) = (episodes.get(k), frames.get(k)) else {
                out.push(stop());
                continue;
            };
            self.watched.see(
                fruit_visible(frame, fruit_id(episode)),
                goal_distance(episode),
                CommandKind::of(&command),
            );
            let decision = OrchardDecision {
                index: self.index,
                episode,
                frame,
                command: &command,
                rule: self
                    .policy
                    .decisions
                    .get(k)
                    .copied()
                    .unwrap_or(Rule::Network),
                mask: self
                    .policy
                    .last
                    .get(k)
                    .map(|p| p.mask.as_slice())
                    .unwrap_or(&[]),
            };
            if self.cancelled || (self.watch)(&decision) == Watch::Stop {
                self.cancelled = true;
                out.push(stop());
            } else {
                out.push(command);
            }
        }
        self.index += 1;
        out
    }
}

/// A flown orchard flight.
pub struct FlownOrchardFlight {
    /// The episode, flown.
    pub episode: Episode,
    /// Whether the watcher ended it.
    pub cancelled: bool,
    /// What the policy saw and did over the flight (fruit shown, closest approach).
    pub watched: Watched,
}

impl FlownOrchardFlight {
    /// How the flight ended, as the summary says it: `reached` (the pre-grasp pose),
    /// `timed-out`, `crashed`, `left-area` or `cancelled`.
    pub fn ending(&self) -> &'static str {
        if self.cancelled {
            return "cancelled";
        }
        match self.episode.outcome() {
            Some(Outcome::Success) => "reached",
            Some(Outcome::Crash) => "crashed",
            Some(Outcome::LeftPath) => "left-area",
            Some(Outcome::Timeout | Outcome::Missed) | None => "timed-out",
        }
    }
}

/// Flies `plan` with `policy` (a student policy for one episode), telling `watch` each
/// decision.
pub fn fly_watched(
    renderer: &mut Renderer,
    plan: &OrchardFlightPlan,
    vision: &VisionConfig,
    policy: &mut StudentPolicy,
    watch: &mut dyn FnMut(&OrchardDecision<'_>) -> Watch,
) -> Result<FlownOrchardFlight, LearnError> {
    let mut eps = ImageEpisodes::new(&[plan.spec()], vision.clone()).map_err(sim_err)?;
    let mut watching = Watching {
        policy,
        watch,
        index: 0,
        cancelled: false,
        watched: Watched::default(),
        error: None,
    };
    eps.run_batched(renderer, &mut watching).map_err(sim_err)?;
    if let Some(e) = watching.error {
        return Err(e);
    }
    let (cancelled, watched) = (watching.cancelled, watching.watched);
    let episode = eps
        .into_episodes()
        .pop()
        .ok_or_else(|| LearnError::Sim("the flight returned no episode".into()))?;
    Ok(FlownOrchardFlight {
        episode,
        cancelled,
        watched,
    })
}
