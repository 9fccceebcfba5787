//! The RL side's rollouts: PVN2 flying with Stage 1 frozen and Stage 2's actions *sampled*
//! from its distributions, each step recorded with what PPO needs (Stage 2's inputs, the
//! action, its log-probability, the value estimate) and its intrinsic reward
//! ([`super::rewards`]).
//!
//! A step's reward depends on where its action took the drone, which the policy only sees
//! at the next decision: so each step's reward is settled at the next call (with that call's
//! position and Stage 1 predictions), on stopping (where the drone is), or by
//! [`RlRolloutPolicy::finish`] for episodes the simulator ended. Leaving the ground-truth path
//! ends the episode with a stop command.

use aviary_proto::{Action, VelocityCommand};
use aviary_sim::episode::vision::{BatchImagePolicy, VisionConfig};
use aviary_sim::episode::{Command, Episode};
use aviary_sim::math::DVec2;
use aviary_sim::render::Frame;
use aviary_sim::rng::SimRng;
use burn::tensor::{Device, Tensor, TensorData};

use crate::LearnError;
use crate::pvn::control::{ActionDistribution, CROP, ControlInput, ControlNet, SPEED_SCALE};
use crate::pvn::oracle_data::{LandmarkLabel, OracleEpisode, OracleStep};
use crate::pvn::policy::{Pvn2Networks, Pvn2Policy, VisitationFrame, stop};
use crate::rl::distributions::{
    bernoulli_entropy, bernoulli_log_prob, normal_entropy, normal_log_prob, sample_bernoulli,
    sample_normal,
};
use crate::rl::ppo::Evaluation;
use crate::tensors::to_vec;
use aviary_sim::episode::Task;

use super::rewards::{RewardBreakdown, RewardConfig, RewardTracker, StepInput};

/// One decision of a rollout.
#[derive(Debug, Clone, PartialEq)]
pub struct RlStep {
    /// Sim time of the decision, seconds.
    pub t: f64,
    /// Stage 2's visitation crop, `[2, 16, 16]` row-major.
    pub visitation: Vec<f32>,
    /// Stage 2's structure map, `[2, 16, 16]`.
    pub structure: Vec<f32>,
    /// P(visit outside), P(goal outside).
    pub outside: [f32; 2],
    /// The sampled action: forward speed and yaw rate (normalised, before clipping) and stop
    /// (0 or 1).
    pub action: [f32; 3],
    /// Log-probability of the action under the rollout's weights.
    pub log_prob: f32,
    /// The value estimate of the state.
    pub value: f32,
    /// The step's reward.
    pub reward: RewardBreakdown,
}

/// One rollout episode.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RlEpisode {
    /// Its decisions, in order.
    pub steps: Vec<RlStep>,
    /// Whether it ended by leaving the ground-truth path.
    pub left_path: bool,
    /// Whether it ended by Stage 2 choosing to stop.
    pub stopped: bool,
    /// The states it visited as Stage 1 training data (frames, poses, the flown actions in
    /// m/s and rad/s, the instruction's ground-truth path), when the policy records them
    /// ([`RlRolloutPolicy::recording_states`]).
    pub visited: Option<OracleEpisode>,
}

impl RlEpisode {
    /// Sum of the rewards (undiscounted).
    pub fn total_reward(&self) -> f64 {
        self.steps.iter().map(|s| s.reward.total).sum()
    }
}

/// Log-probabilities and entropies of `actions` (`[b, 3]`: v, w, stop) under `d`, summed
/// over the action's three independent components.
pub fn action_log_prob(d: &ActionDistribution, actions: Tensor<2>) -> (Tensor<1>, Tensor<1>) {
    let b = actions.dims()[0];
    let col = |i: usize| actions.clone().narrow(1, i, 1).reshape([b]);
    let lp = normal_log_prob(col(0), d.v_mean.clone(), d.v_std.clone())
        + normal_log_prob(col(1), d.w_mean.clone(), d.w_std.clone())
        + bernoulli_log_prob(col(2), d.stop_logit.clone());
    let h = normal_entropy(d.v_std.clone())
        + normal_entropy(d.w_std.clone())
        + bernoulli_entropy(d.stop_logit.clone());
    (lp, h)
}

/// Stage 2's inputs of stored steps as a batch.
pub fn control_input(steps: &[&RlStep], device: &Device) -> ControlInput {
    let b = steps.len();
    let plane = CROP * CROP * 2;
    let cat = |f: &dyn Fn(&RlStep) -> &[f32], len: usize| -> Vec<f32> {
        let mut v = Vec::with_capacity(b * len);
        for s in steps {
            v.extend_from_slice(f(s));
        }
        v
    };
    let vis = cat(&|s| &s.visitation, plane);
    let st = cat(&|s| &s.structure, plane);
    let out: Vec<f32> = steps.iter().flat_map(|s| s.outside).collect();
    ControlInput {
        visitation: Tensor::from_data(TensorData::new(vis, [b, 2, CROP, CROP]), device),
        structure: Tensor::from_data(TensorData::new(st, [b, 2, CROP, CROP]), device),
        outside: Tensor::from_data(TensorData::new(out, [b, 2]), device),
    }
}

/// PPO's view of stored steps under `net`'s current weights.
pub fn evaluate_steps(net: &ControlNet, steps: &[&RlStep], device: &Device) -> Evaluation {
    let x = control_input(steps, device);
    let d = net.forward(&x);
    let acts: Vec<f32> = steps.iter().flat_map(|s| s.action).collect();
    let actions = Tensor::from_data(TensorData::new(acts, [steps.len(), 3]), device);
    let (log_prob, entropy) = action_log_prob(&d, actions);
    Evaluation {
        log_prob,
        entropy,
        value: net.value(&x),
    }
}

/// The flying command of a sampled action (the simulator gets clipped values).
fn command(v: f32, w: f32, stop_now: bool) -> Command {
    Command::Action(Action::Velocity(VelocityCommand {
        v_forward: (f64::from(v) * SPEED_SCALE).clamp(0.0, SPEED_SCALE),
        yaw_rate: f64::from(w).clamp(-1.0, 1.0),
        stop: stop_now,
    }))
}

/// Per-episode bookkeeping.
#[derive(Default)]
struct Track {
    tracker: Option<RewardTracker>,
    episode: RlEpisode,
    /// The last step's reward is not settled yet.
    pending: bool,
    ended: bool,
    last_frame: Option<VisitationFrame>,
    states: Vec<OracleStep>,
}

/// PVN2 with sampled Stage 2 actions, recording rollouts for PPO.
pub struct RlRolloutPolicy {
    inner: Pvn2Policy,
    rewards: RewardConfig,
    rng: SimRng,
    device: Device,
    tracks: Vec<Track>,
    record_states: bool,
    /// The first error a step hit (the simulator's policy interface cannot return one).
    pub error: Option<LearnError>,
}

fn position(ep: &Episode) -> DVec2 {
    let p = ep.pose().position;
    DVec2::new(p[0], p[1])
}

impl RlRolloutPolicy {
    /// Rollouts of a batch of `episodes` with `nets`, rewards `rewards` and action samples
    /// drawn from `rng`.
    pub fn new(
        nets: Pvn2Networks,
        vision: VisionConfig,
        rewards: RewardConfig,
        rng: SimRng,
        device: Device,
        episodes: usize,
    ) -> Self {
        Self {
            inner: Pvn2Policy::new(nets, vision, 0.5, device.clone(), episodes, false),
            rewards,
            rng,
            device,
            tracks: (0..episodes).map(|_| Track::default()).collect(),
            record_states: false,
            error: None,
        }
    }

    /// The same policy keeping every visited frame and pose ([`RlEpisode::visited`]).
    pub fn recording_states(mut self) -> Self {
        self.record_states = true;
        self
    }

    fn settle(&mut self, id: usize, input: StepInput<'_>) -> bool {
        let Some(t) = self.tracks.get_mut(id) else {
            return true;
        };
        let (Some(tracker), Some(last)) = (t.tracker.as_mut(), t.episode.steps.last_mut()) else {
            return false;
        };
        let (r, done) = tracker.step(&input);
        last.reward = r;
        t.pending = false;
        if done {
            t.ended = true;
            t.episode.stopped = input.stopped;
            t.episode.left_path = r.off_path != 0.0;
        }
        done
    }

    /// Settles the last step of every episode the simulator ended (time limit, crash) from
    /// its final pose, and returns the rollouts in the batch's order.
    pub fn finish(mut self, flown: &[Episode]) -> Result<Vec<RlEpisode>, LearnError> {
        if let Some(e) = self.error.take() {
            return Err(e);
        }
        for (id, ep) in flown.iter().enumerate() {
            let Some(t) = self.tracks.get(id) else {
                continue;
            };
            if !t.pending {
                continue;
            }
            let Some(frame) = t.last_frame.clone() else {
                continue;
            };
            let action = t.episode.steps.last().map_or((0.0, 0.0), |s| {
                (f64::from(s.action[0]), f64::from(s.action[1]))
            });
            self.settle(
                id,
                StepInput {
                    trajectory: &frame.trajectory,
                    goal: &frame.goal,
                    p_goal_unobserved: f64::from(frame.outside[1]),
                    position: position(ep),
                    action,
                    stopped: false,
                    ended: true,
                },
            );
        }
        let record = self.record_states;
        Ok(self
            .tracks
            .into_iter()
            .zip(flown)
            .map(|(t, ep)| {
                let mut out = t.episode;
                if record && let Task::Arena(a) = ep.task() {
                    let (landmarks, mentioned) = LandmarkLabel::of_task(a);
                    out.visited = Some(OracleEpisode {
                        seed: ep.spec().seed,
                        instruction: a.instruction.text.clone(),
                        segments: a.instruction.segments.len(),
                        path: a.instruction.path.iter().map(|p| [p.x, p.y]).collect(),
                        success: ep.summary().success,
                        bounds_min: [a.arena.world.bounds_min.x, a.arena.world.bounds_min.y],
                        bounds_max: [a.arena.world.bounds_max.x, a.arena.world.bounds_max.y],
                        landmarks,
                        mentioned,
                        steps: t.states,
                    });
                }
                out
            })
            .collect())
    }

    fn act(
        &mut self,
        ids: &[usize],
        episodes: &[&Episode],
        frames: &[Frame],
    ) -> Result<Vec<Command>, LearnError> {
        let Some(step) = self.inner.stage1_step(ids, episodes, frames) else {
            return Ok(ids.iter().map(|_| stop()).collect());
        };
        let globals = self.inner.global_frames(&step, ids, episodes);
        let net = &self.inner.networks().control;
        let d = net.forward(&step.input);
        let value = to_vec(net.value(&step.input))?;
        let (vm, vs) = (to_vec(d.v_mean.clone())?, to_vec(d.v_std.clone())?);
        let (wm, ws) = (to_vec(d.w_mean.clone())?, to_vec(d.w_std.clone())?);
        let logit = to_vec(d.stop_logit.clone())?;
        let vis = to_vec(step.input.visitation.clone())?;
        let st = to_vec(step.input.structure.clone())?;
        let out = to_vec(step.input.outside.clone())?;
        let b = ids.len();
        let mut actions = Vec::with_capacity(b * 3);
        for k in 0..b {
            actions.push(sample_normal(&mut self.rng, vm[k], vs[k]));
            actions.push(sample_normal(&mut self.rng, wm[k], ws[k]));
            actions.push(sample_bernoulli(&mut self.rng, logit[k]));
        }
        let at = Tensor::from_data(TensorData::new(actions.clone(), [b, 3]), &self.device);
        let log_prob = to_vec(action_log_prob(&d, at).0)?;
        let plane = 2 * CROP * CROP;
        let mut commands = Vec::with_capacity(b);
        for (k, (&id, ep)) in ids.iter().zip(episodes).enumerate() {
            if self.tracks.len() <= id {
                self.tracks.resize_with(id + 1, Track::default);
            }
            let pos = position(ep);
            if self.tracks[id].tracker.is_none()
                && let Some((grid, path)) = self.inner.flight_map(id)
            {
                let path = path.iter().map(|p| DVec2::new(p[0], p[1])).collect();
                self.tracks[id].tracker =
                    Some(RewardTracker::new(self.rewards.clone(), grid, path, pos));
            }
            let Some(frame) = globals.get(k).cloned().flatten() else {
                commands.push(stop());
                continue;
            };
            if self.tracks[id].ended {
                commands.push(stop());
                continue;
            }
            if self.tracks[id].pending {
                let a = self.tracks[id]
                    .episode
                    .steps
                    .last()
                    .map_or((0.0, 0.0), |s| {
                        (f64::from(s.action[0]), f64::from(s.action[1]))
                    });
                let done = self.settle(
                    id,
                    StepInput {
                        trajectory: &frame.trajectory,
                        goal: &frame.goal,
                        p_goal_unobserved: f64::from(frame.outside[1]),
                        position: pos,
                        action: a,
                        stopped: false,
                        ended: false,
                    },
                );
                if done {
                    commands.push(stop());
                    continue;
                }
            }
            let [v, w, s] = [actions[3 * k], actions[3 * k + 1], actions[3 * k + 2]];
            self.tracks[id].episode.steps.push(RlStep {
                t: ep.time(),
                visitation: vis[k * plane..(k + 1) * plane].to_vec(),
                structure: st[k * plane..(k + 1) * plane].to_vec(),
                outside: [out[2 * k], out[2 * k + 1]],
                action: [v, w, s],
                log_prob: log_prob[k],
                value: value[k],
                reward: RewardBreakdown::default(),
            });
            self.tracks[id].pending = true;
            if self.record_states
                && let Some(f) = frames.get(k)
            {
                let p = ep.pose();
                self.tracks[id].states.push(OracleStep {
                    rgb: f.rgb.clone(),
                    pose: [
                        p.position[0] as f32,
                        p.position[1] as f32,
                        p.position[2] as f32,
                        p.yaw as f32,
                        p.pitch as f32,
                        p.roll as f32,
                    ],
                    action: [
                        (f64::from(v) * SPEED_SCALE).clamp(0.0, SPEED_SCALE) as f32,
                        w.clamp(-1.0, 1.0),
                        s,
                    ],
                });
            }
            if s >= 0.5 {
                self.settle(
                    id,
                    StepInput {
                        trajectory: &frame.trajectory,
                        goal: &frame.goal,
                        p_goal_unobserved: f64::from(frame.outside[1]),
                        position: pos,
                        action: (f64::from(v), f64::from(w)),
                        stopped: true,
                        ended: false,
                    },
                );
                commands.push(stop());
            } else {
                commands.push(command(v, w, false));
            }
            self.tracks[id].last_frame = Some(frame);
        }
        Ok(commands)
    }
}

impl BatchImagePolicy for RlRolloutPolicy {
    fn act_batch(
        &mut self,
        ids: &[usize],
        episodes: &[&Episode],
        frames: &[Frame],
    ) -> Vec<Command> {
        match self.act(ids, episodes, frames) {
            Ok(c) => c,
            Err(e) => {
                self.error.get_or_insert(e);
                ids.iter().map(|_| stop()).collect()
            }
        }
    }
}

/// Flies the first `n` episodes of `cfg`'s evaluation set with `nets`, Stage 2 sampling its
/// actions as in training: each episode's record (what jobs log) with its rollout (the
/// per-step rewards and value estimates).
pub fn record_rl_episodes(
    cfg: &crate::pvn::config::Pvn2TrainConfig,
    nets: &Pvn2Networks,
    n: usize,
    device: &Device,
) -> Result<Vec<(aviary_proto::EpisodeRecord, RlEpisode)>, LearnError> {
    let mut renderer =
        aviary_sim::render::Renderer::new().map_err(|e| LearnError::Sim(e.to_string()))?;
    let cases = crate::pvn::eval::eval_set(cfg, n).cases(0..n)?;
    let episodes: Vec<Episode> = cases.into_iter().map(|c| c.episode).collect();
    let mut policy = RlRolloutPolicy::new(
        nets.clone(),
        cfg.vision.clone(),
        cfg.sureal.rl.rewards.clone(),
        aviary_sim::rng::stream(cfg.seed, 0x10c),
        device.clone(),
        episodes.len(),
    );
    let flown = crate::pvn::eval::fly(&mut renderer, episodes, &cfg.vision, &mut policy)?;
    let rollouts = policy.finish(&flown)?;
    Ok(flown.iter().map(Episode::record).zip(rollouts).collect())
}

#[cfg(test)]
mod tests {
    use aviary_proto::WorldKind;
    use aviary_sim::episode::vision::ImageEpisodes;
    use aviary_sim::render::Renderer;

    use super::*;
    use crate::pvn::eval::fly;
    use crate::pvn::oracle_data::oracle_specs;
    use crate::pvn::stage1::Stage1Config;
    use crate::seeded_init::seeded;
    use crate::text::Vocabulary;

    /// Rollouts of two arena episodes with untrained networks: flown to the end, or (with
    /// `one_decision`) stopped by the test after the first decision, as a simulator time
    /// limit would.
    fn rollouts(seed: u64, one_decision: bool) -> Result<Vec<RlEpisode>, LearnError> {
        let device = Device::flex();
        let specs = oracle_specs(WorldKind::ArenaCage, 70, 2);
        let episodes: Vec<Episode> = specs
            .iter()
            .map(|s| Episode::new(s).map_err(|e| LearnError::Sim(e.to_string())))
            .collect::<Result<_, _>>()?;
        let texts: Vec<String> = episodes
            .iter()
            .filter_map(|e| match e.task() {
                aviary_sim::episode::Task::Arena(a) => Some(a.instruction.text.clone()),
                aviary_sim::episode::Task::Orchard(_) => None,
            })
            .collect();
        let vocab = Vocabulary::build(texts.iter().map(String::as_str), 1);
        let cfg = Stage1Config::default();
        let nets = Pvn2Networks {
            stage1: seeded(&device, seed, |d| cfg.init(vocab.len(), d)),
            cfg,
            control: seeded(&device, seed + 1, ControlNet::new),
            vocab,
            grounder: None,
        };
        let vision = VisionConfig::default();
        let mut policy = RlRolloutPolicy::new(
            nets,
            vision.clone(),
            RewardConfig::default(),
            aviary_sim::rng::stream(seed, 77),
            device,
            episodes.len(),
        );
        let mut renderer = Renderer::new().map_err(|e| LearnError::Sim(e.to_string()))?;
        let flown = if one_decision {
            let eps = ImageEpisodes::from_episodes(episodes, vision.clone());
            let frames = eps
                .observe(&mut renderer)
                .map_err(|e| LearnError::Sim(e.to_string()))?;
            let mut episodes = eps.into_episodes();
            let refs: Vec<&Episode> = episodes.iter().collect();
            let commands = policy.act_batch(&[0, 1], &refs, &frames);
            for (e, c) in episodes.iter_mut().zip(&commands) {
                e.step(c).map_err(|e| LearnError::Sim(e.to_string()))?;
            }
            episodes
        } else {
            fly(&mut renderer, episodes, &vision, &mut policy)?
        };
        let net = policy.inner.networks().control.clone();
        let out = policy.finish(&flown)?;
        // The stored inputs and actions reproduce each step's log-probability and value.
        let steps: Vec<&RlStep> = out.iter().flat_map(|e| &e.steps).collect();
        let eval = evaluate_steps(&net, &steps, &Device::flex());
        let (lp, v) = (to_vec(eval.log_prob)?, to_vec(eval.value)?);
        for ((s, lp), v) in steps.iter().zip(&lp).zip(&v) {
            assert!((s.log_prob - lp).abs() < 1e-4, "{} vs {lp}", s.log_prob);
            assert!((s.value - v).abs() < 1e-5);
        }
        Ok(out)
    }

    /// Untrained networks flying two arena episodes: every step's reward is settled (each
    /// carries the step penalty) and adds up, each episode ends one way or another, and the
    /// same seed gives the same rollouts.
    #[test]
    fn rollouts_record_settled_rewards_and_are_deterministic() -> Result<(), LearnError> {
        let a = rollouts(3, false)?;
        assert_eq!(a.len(), 2);
        for ep in &a {
            assert!(!ep.steps.is_empty());
            for s in &ep.steps {
                let r = s.reward;
                assert_eq!(r.step, -0.04, "{r:?}");
                let sum = r.visitation + r.exploration + r.stop + r.step + r.action + r.off_path;
                assert!((r.total - sum).abs() < 1e-12);
                assert!(s.action[2] == 0.0 || s.action[2] == 1.0);
            }
            // Only the last step can stop or leave the path.
            for s in &ep.steps[..ep.steps.len() - 1] {
                assert_eq!((s.reward.stop, s.reward.off_path), (0.0, 0.0));
                assert_eq!(s.action[2], 0.0);
            }
        }
        assert_eq!(rollouts(3, false)?, a);
        Ok(())
    }

    /// An episode the simulator ends after a decision that did not stop still gets that
    /// decision's reward, settled from its final pose, with the stop reward of where it
    /// ended.
    #[test]
    fn finish_settles_the_last_decision_of_ended_episodes() -> Result<(), LearnError> {
        for seed in [3, 4] {
            for ep in rollouts(seed, true)? {
                assert_eq!(ep.steps.len(), 1);
                assert_eq!(ep.steps[0].reward.step, -0.04);
                assert_eq!(ep.stopped, ep.steps[0].action[2] == 1.0);
                // Stopped or not, the end is scored as a stop where it came (unless the
                // drone left the path).
                let r = ep.steps[0].reward;
                assert!(r.stop < 0.0 || r.off_path != 0.0, "{r:?}");
            }
        }
        Ok(())
    }
}
