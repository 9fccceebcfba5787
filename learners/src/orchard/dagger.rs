//! Asynchronous DAgger. A rollout worker flies the current student in parallel rendered
//! episodes while the learner keeps training; the teacher labels every visited state, and
//! states where the student's waypoints are more than epsilon from the teacher's are sent
//! back; epsilon decays every round down to its floor (2.5 cm by default).
//!
//! It runs on the task-agnostic runtime ([`crate::runtime`]): the learner publishes its
//! segmenter and student as one [`Weights`] publication (parts [`SEGMENTER`] and
//! [`STUDENT`]), and the worker's rounds travel as [`SampleBatch`]es whose header is a JSON
//! [`RoundHeader`] and whose payload is a dataset shard.

use std::sync::Arc;

use aviary_proto::{EpisodeSpec, Pose};
use aviary_sim::episode::vision::{BatchImagePolicy, ImageEpisodes};
use aviary_sim::episode::{Command, Episode, Task};
use aviary_sim::experts::{SearchingTeacher, SearchingTeacherParams};
use aviary_sim::render::{Frame, Renderer};
use aviary_sim::world::occlusion::HALF_FOV_RAD;
use burn::tensor::Device;
use rayon::prelude::*;

use crate::LearnError;
use crate::runtime::cancel::Cancel;
use crate::runtime::samples::{SampleBatch, SampleChannel};
use crate::runtime::weights::{WeightChannel, Weights};
use crate::runtime::worker::{Pace, Rollout, WorkerReport, run_rollout_worker};

use super::config::ClosedLoopConfig;
use super::config::OrchardTrainConfig;
use super::dataset::encode_shard;
use super::policy::{Decision, Networks, StudentPolicy, network_acts};
use super::sample::{Sample, waypoint_distance, waypoints_of};
use super::teacher_data::{fruit_id, fruit_visible, orchard_spec, sim_err};
use crate::tensors::weights_from_bytes;

/// Name of the segmenter's part in a publication.
pub const SEGMENTER: &str = "segmenter";
/// Name of the student's part in a publication.
pub const STUDENT: &str = "student";

/// The learner's publication `version` at `step`: segmenter and student safetensors bytes.
pub fn publication(
    version: u64,
    step: u64,
    segmenter: Arc<Vec<u8>>,
    student: Arc<Vec<u8>>,
) -> Weights {
    Weights {
        version,
        step,
        parts: vec![(SEGMENTER.into(), segmenter), (STUDENT.into(), student)],
    }
}

/// What a DAgger round reports besides its samples (a [`SampleBatch`]'s JSON header).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RoundHeader {
    /// Epsilon of the round, metres.
    pub epsilon_m: f64,
    /// Episodes flown.
    pub episodes: usize,
    /// Episodes that reached the pre-grasp pose.
    pub successes: usize,
    /// States visited.
    pub visited: usize,
}

/// One rollout round's aggregated samples, as the learner reads them.
#[derive(Debug, Clone)]
pub struct SamplesMessage {
    /// Round number (0-based, over the whole run).
    pub round: u64,
    /// Version of the weights that flew.
    pub weights_version: u64,
    /// Epsilon, episode and success counts of the round.
    pub header: RoundHeader,
    /// The kept samples as a dataset shard (`dataset::encode_shard`).
    pub shard: Vec<u8>,
}

/// The name DAgger's rollout worker sends under.
const WORKER: &str = "orchard-dagger";

impl SamplesMessage {
    /// The message as a runtime batch.
    pub fn into_batch(self) -> Result<SampleBatch, LearnError> {
        let header = serde_json::to_vec(&self.header).map_err(|e| LearnError::Data {
            path: "dagger round header".into(),
            problem: e.to_string(),
        })?;
        Ok(SampleBatch {
            worker: WORKER.into(),
            round: self.round,
            weights_version: self.weights_version,
            header,
            payload: self.shard,
        })
    }

    /// Reads a batch a DAgger worker sent.
    pub fn from_batch(batch: SampleBatch) -> Result<Self, LearnError> {
        let header = serde_json::from_slice(&batch.header).map_err(|e| LearnError::Data {
            path: format!("dagger round {} header", batch.round),
            problem: e.to_string(),
        })?;
        Ok(Self {
            round: batch.round,
            weights_version: batch.weights_version,
            header,
            shard: batch.payload,
        })
    }
}

/// Epsilon of round `round`, metres.
pub fn epsilon(cfg: &OrchardTrainConfig, round: u64) -> f64 {
    let d = &cfg.dagger;
    (d.epsilon_start_m * d.epsilon_decay.powi(round.min(1000) as i32)).max(d.epsilon_min_m)
}

/// The student flying, the teacher labelling.
struct LabellingPolicy {
    student: StudentPolicy,
    policy: ClosedLoopConfig,
    params: SearchingTeacherParams,
    seen: Vec<bool>,
    epsilon: f64,
    record_every: u32,
    visited: usize,
    kept: Vec<Sample>,
}

impl BatchImagePolicy for LabellingPolicy {
    fn act_batch(
        &mut self,
        ids: &[usize],
        episodes: &[&Episode],
        frames: &[Frame],
    ) -> Vec<Command> {
        let commands = self.student.act_batch(ids, episodes, frames);
        for ((&i, ep), f) in ids.iter().zip(episodes).zip(frames) {
            self.seen[i] |= fruit_visible(f, fruit_id(ep));
        }
        // The states this frame records: a recorded step where the network's output flew
        // and the target tree is in view (see `target_in_view`). Only they are labelled:
        // each label is a DDP plan from that state.
        let recorded: Vec<(usize, &Episode)> = ids
            .iter()
            .zip(episodes)
            .enumerate()
            .filter(|&(k, (&i, ep))| {
                ep.steps().is_multiple_of(self.record_every)
                    && self.student.last.get(k).is_some_and(|p| {
                        self.student.decisions.get(k) == Some(&Decision::Network)
                            && network_acts(&self.policy, &p.true_mask, self.seen[i])
                    })
                    && target_in_view(ep)
            })
            .map(|(k, (_, ep))| (k, *ep))
            .collect();
        self.visited += ids
            .iter()
            .zip(episodes)
            .enumerate()
            .filter(|(k, (_, ep))| {
                ep.steps().is_multiple_of(self.record_every) && self.student.last.get(*k).is_some()
            })
            .count();
        let labels: Vec<_> = recorded
            .par_iter()
            .map(|&(k, ep)| {
                let seen = self.seen[ids[k]];
                waypoints_of(&SearchingTeacher::label(ep, seen, &self.params))
            })
            .collect();
        for (&(k, ep), label) in recorded.iter().zip(labels) {
            let (Some(label), Some(p)) = (label, self.student.last.get(k)) else {
                continue;
            };
            if waypoint_distance(&p.waypoints, &label) > self.epsilon {
                self.kept.push(Sample {
                    rgb: p.rgb.clone(),
                    mask: p.true_mask.clone(),
                    waypoints: label,
                    seen: self.seen[ids[k]],
                    seed: ep.spec().seed,
                });
            }
        }
        commands
    }
}

/// Whether the target tree's canopy centre lies inside the camera's horizontal field of view.
/// Where it does not (a student that turned away from it), the teacher's label (turn back
/// to the target) is not a function of the image, which shows another tree or open ground
/// just like states where the label says something else; such samples taught earlier runs to
/// spin, so DAgger leaves them out.
fn target_in_view(ep: &Episode) -> bool {
    let Task::Orchard(o) = ep.task() else {
        return true;
    };
    let c = o.orchard.target().canopy_centre;
    point_in_horizontal_view(&ep.pose(), [c.x, c.y])
}

/// Whether the ground-plane point `xy` (world, metres) lies within the camera's horizontal
/// field of view from `pose`.
fn point_in_horizontal_view(pose: &Pose, xy: [f64; 2]) -> bool {
    let bearing = (xy[1] - pose.position[1]).atan2(xy[0] - pose.position[0]) - pose.yaw;
    aviary_sim::math::wrap_angle(bearing).abs() < HALF_FOV_RAD
}

/// The specs of DAgger round `round`.
pub fn round_specs(cfg: &OrchardTrainConfig, round: u64) -> Vec<EpisodeSpec> {
    let n = cfg.dagger.episodes_per_round;
    (0..n)
        .map(|i| {
            let k = round as usize * n + i;
            let seed = cfg.seed.wrapping_mul(1_000_000) + 500_000 + k as u64;
            orchard_spec(cfg.dagger.scenarios.scenario(k), seed)
        })
        .collect()
}

/// Networks for inference from published weights.
pub fn networks_from(
    cfg: &OrchardTrainConfig,
    w: &Weights,
    device: &Device,
) -> Result<Networks, LearnError> {
    let part = |name: &str| {
        w.part(name).ok_or_else(|| LearnError::Checkpoint {
            path: format!("published weights v{}", w.version),
            problem: format!("no {name} part"),
        })
    };
    Ok(Networks {
        segmenter: weights_from_bytes(cfg.segmenter.model.init(device), part(SEGMENTER)?)?,
        student: weights_from_bytes(cfg.student.model.init(device), part(STUDENT)?)?,
        bins: cfg.student.bins.clone(),
        size: cfg.render_size(),
        factor: cfg.downsample,
    })
}

/// Flies one DAgger round with `nets` and returns its message.
pub fn rollout_round(
    cfg: &OrchardTrainConfig,
    renderer: &mut Renderer,
    nets: Networks,
    weights_version: u64,
    round: u64,
    device: &Device,
) -> Result<SamplesMessage, LearnError> {
    let specs = round_specs(cfg, round);
    let mut eps = ImageEpisodes::new(&specs, cfg.vision.clone()).map_err(sim_err)?;
    let eps_m = epsilon(cfg, round);
    let mut policy = LabellingPolicy {
        student: StudentPolicy::new(nets, cfg.policy.clone(), device.clone(), specs.len()),
        policy: cfg.policy.clone(),
        params: cfg.teacher.teacher.clone(),
        seen: vec![false; specs.len()],
        epsilon: eps_m,
        record_every: cfg.dagger.record_every.max(1) as u32,
        visited: 0,
        kept: Vec::new(),
    };
    eps.run_batched(renderer, &mut policy).map_err(sim_err)?;
    if let Some(e) = policy.student.error.take() {
        return Err(e);
    }
    let successes = eps
        .episodes()
        .iter()
        .filter(|e| e.summary().success)
        .count();
    let mut kept = policy.kept;
    kept.sort_by_key(|s| s.seed);
    Ok(SamplesMessage {
        round,
        weights_version,
        header: RoundHeader {
            epsilon_m: eps_m,
            episodes: specs.len(),
            successes,
            visited: policy.visited,
        },
        shard: encode_shard(&kept, cfg.render_size()).map_err(LearnError::Sim)?,
    })
}

/// DAgger's rounds for the runtime's rollout loop.
struct DaggerRollout<'a> {
    cfg: &'a OrchardTrainConfig,
    renderer: Renderer,
    device: Device,
}

impl Rollout for DaggerRollout<'_> {
    type Networks = Networks;
    type Error = LearnError;

    fn load(&mut self, weights: &Weights) -> Result<Networks, LearnError> {
        networks_from(self.cfg, weights, &self.device)
    }

    fn fly(
        &mut self,
        nets: &Networks,
        version: u64,
        round: u64,
    ) -> Result<SampleBatch, LearnError> {
        let device = self.device.clone();
        rollout_round(
            self.cfg,
            &mut self.renderer,
            nets.clone(),
            version,
            round,
            &device,
        )?
        .into_batch()
    }
}

/// Where DAgger's rollouts run while the learner trains. The learner publishes on `weights`
/// and drains `samples`; a host starts whatever flies the rounds (from `first_round` on) and
/// returns a handle that ends, with what the rollouts did, once `cancel` is set.
pub trait RolloutHost: Send + Sync {
    /// Starts the rollouts of one DAgger stage.
    fn start(
        &self,
        cfg: &OrchardTrainConfig,
        weights: Arc<dyn WeightChannel>,
        samples: Arc<dyn SampleChannel>,
        cancel: Cancel,
        first_round: u64,
    ) -> std::thread::JoinHandle<Result<WorkerReport, LearnError>>;
}

/// The in-process host: one worker thread running [`run_worker`].
#[derive(Debug, Clone, Copy, Default)]
pub struct LocalRollouts;

impl RolloutHost for LocalRollouts {
    fn start(
        &self,
        cfg: &OrchardTrainConfig,
        weights: Arc<dyn WeightChannel>,
        samples: Arc<dyn SampleChannel>,
        cancel: Cancel,
        first_round: u64,
    ) -> std::thread::JoinHandle<Result<WorkerReport, LearnError>> {
        let cfg = cfg.clone();
        // A detached thread, not a scoped one: a cancelled run returns at once while the
        // worker finishes its round in the background and drops it.
        std::thread::spawn(move || {
            run_worker(
                &cfg,
                weights.as_ref(),
                samples.as_ref(),
                &cancel,
                first_round,
            )
        })
    }
}

/// One DAgger rollout worker that is driven from outside (another process, a Ray actor):
/// [`RemoteRollout::fly`] flies one round with the given publication, keeping the networks
/// built from the newest version it saw.
pub struct RemoteRollout {
    cfg: OrchardTrainConfig,
    renderer: Renderer,
    device: Device,
    current: Option<(u64, Networks)>,
}

impl RemoteRollout {
    /// A worker for runs of `cfg` (validated here).
    pub fn new(cfg: OrchardTrainConfig) -> Result<Self, LearnError> {
        cfg.validate()?;
        Ok(Self {
            cfg,
            renderer: Renderer::new().map_err(sim_err)?,
            device: Device::flex(),
            current: None,
        })
    }

    /// Flies round `round` with `weights` (networks are rebuilt only for a new version).
    pub fn fly(&mut self, weights: &Weights, round: u64) -> Result<SampleBatch, LearnError> {
        if self.current.as_ref().map(|(v, _)| *v) != Some(weights.version) {
            let nets = networks_from(&self.cfg, weights, &self.device)?;
            self.current = Some((weights.version, nets));
        }
        let Some((version, nets)) = self.current.as_ref() else {
            return Err(LearnError::Sim("no networks loaded".into()));
        };
        let device = self.device.clone();
        rollout_round(
            &self.cfg,
            &mut self.renderer,
            nets.clone(),
            *version,
            round,
            &device,
        )?
        .into_batch()
    }
}

/// The rollout worker: from round `first_round` until `cancel` is set, flies a round with
/// the newest weights on `weights` (one per version when `dagger.synchronous`) and sends its
/// samples to `samples`.
pub fn run_worker(
    cfg: &OrchardTrainConfig,
    weights: &dyn WeightChannel,
    samples: &dyn SampleChannel,
    cancel: &Cancel,
    first_round: u64,
) -> Result<WorkerReport, LearnError> {
    let mut rollout = DaggerRollout {
        cfg,
        renderer: Renderer::new().map_err(sim_err)?,
        device: Device::flex(),
    };
    let pace = if cfg.dagger.synchronous {
        Pace::EachVersion
    } else {
        Pace::Newest
    };
    run_rollout_worker(&mut rollout, weights, samples, cancel, first_round, pace)
}

#[cfg(test)]
mod tests {
    use super::*;
    use aviary_proto::OrchardScenario;

    #[test]
    fn horizontal_view_is_the_cameras_field_of_view() {
        let east = Pose::level([0.0, 0.0, 1.5], 0.0);
        assert!(point_in_horizontal_view(&east, [5.0, 0.0]));
        // 40 degrees off the axis is inside the 42-degree half field of view, 45 is not.
        let at = |deg: f64| [5.0 * deg.to_radians().cos(), 5.0 * deg.to_radians().sin()];
        assert!(point_in_horizontal_view(&east, at(40.0)));
        assert!(point_in_horizontal_view(&east, at(-40.0)));
        assert!(!point_in_horizontal_view(&east, at(45.0)));
        assert!(!point_in_horizontal_view(&east, [-5.0, 0.0]));
        // Headings wrap: facing almost due west sees a point due west.
        let west = Pose::level([0.0, 0.0, 1.5], 3.1);
        assert!(point_in_horizontal_view(&west, [-5.0, 0.0]));
        assert!(!point_in_horizontal_view(&west, [5.0, 0.0]));
    }

    #[test]
    fn head_on_starts_face_the_target_tree() -> Result<(), aviary_sim::SimError> {
        for seed in 0..5 {
            let ep = Episode::new(&orchard_spec(OrchardScenario::HeadOn, seed))?;
            assert!(target_in_view(&ep), "seed {seed}");
        }
        Ok(())
    }
}
