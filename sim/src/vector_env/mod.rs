//! Many episodes of one task behind a reinforcement-learning environment interface: one row
//! of numbers per sub-environment in ([`ActionSpace`]), batched observations out (rendered
//! RGB, optionally a class mask and depth, the drone's state, the instruction in arenas),
//! with rewards ([`RewardConfig`]) and terminal flags. An episode that ended is reset on the
//! sub-environment's next step, which ignores its action (Gymnasium's `NEXT_STEP`
//! autoreset), to the next seed of its [`SeedSequence`].
//!
//! The Python package wraps this as a `gymnasium.vector.VectorEnv`; `aviary bench envs`
//! times it from Rust. Physics steps in parallel on rayon's pool; all sub-environments'
//! views render as one batch.

mod actions;
pub mod bench;
mod config;
mod reward;
pub mod seeds;

use rayon::prelude::*;

use aviary_proto::{EpisodeSpec, EpisodeSummary, FieldError, Outcome, PolicySpec, WorldKind};

use crate::episode::{Command, Episode};
use crate::error::SimError;
use crate::render::{RenderError, Renderer, Scene, ViewRequest};
use crate::world::ObjectClass;

pub use actions::{ActionSpace, ORCHARD_MAX_STEP_M, ORCHARD_MAX_YAW_STEP_RAD};
pub use config::VectorEnvConfig;
pub use reward::{RewardConfig, goal_distance};
pub use seeds::SeedSequence;

/// The components of an observation's `state` row: position (world ENU, metres), attitude
/// (yaw, pitch, roll, radians), velocity (world, m/s), body angular rate (FLU, rad/s) and the
/// episode's sim time (seconds).
pub const STATE_NAMES: [&str; 13] = [
    "x_m",
    "y_m",
    "z_m",
    "yaw_rad",
    "pitch_rad",
    "roll_rad",
    "vx_mps",
    "vy_mps",
    "vz_mps",
    "wx_radps",
    "wy_radps",
    "wz_radps",
    "t_s",
];

/// The classes of the `mask` observation: pixel value `i + 1` is `CLASS_NAMES[i]`, 0 is sky.
pub const CLASS_NAMES: [&str; 6] = ["ground", "landmark", "trunk", "canopy", "leaves", "fruit"];

fn class_value(class: Option<ObjectClass>) -> u8 {
    match class {
        None => 0,
        Some(ObjectClass::Ground) => 1,
        Some(ObjectClass::Landmark) => 2,
        Some(ObjectClass::Trunk) => 3,
        Some(ObjectClass::Canopy) => 4,
        Some(ObjectClass::Leaves) => 5,
        Some(ObjectClass::Fruit) => 6,
    }
}

/// Errors of vector environments.
#[derive(Debug, thiserror::Error)]
pub enum VectorEnvError {
    /// A setting, seed or action is invalid; names it.
    #[error("invalid {0}")]
    Invalid(#[from] FieldError),
    /// Building an episode failed.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// Rendering failed.
    #[error(transparent)]
    Render(#[from] RenderError),
}

/// One batch of observations, sub-environment-major, row-major within each image.
#[derive(Debug, Clone, PartialEq)]
pub struct Observations {
    /// RGB8, `num_envs x height x width x 3`.
    pub rgb: Vec<u8>,
    /// Class per pixel ([`CLASS_NAMES`]), `num_envs x height x width`, when configured.
    pub mask: Option<Vec<u8>>,
    /// Planar depth, metres, `num_envs x height x width`, when configured.
    pub depth: Option<Vec<f32>>,
    /// `num_envs x 13` ([`STATE_NAMES`]).
    pub state: Vec<f32>,
    /// Each sub-environment's instruction (arenas; empty for the orchard).
    pub instructions: Vec<String>,
}

/// An episode that ended on this step.
#[derive(Debug, Clone, PartialEq)]
pub struct EndedEpisode {
    /// Outcome, success and the task's metrics (EMD, occlusion, ...).
    pub summary: EpisodeSummary,
    /// Sum of the episode's rewards.
    pub episode_return: f64,
}

/// What one step returns.
#[derive(Debug, Clone, PartialEq)]
pub struct Transition {
    /// Observations after the step (a new episode's first for sub-environments that reset).
    pub observations: Observations,
    /// Rewards of the step.
    pub rewards: Vec<f32>,
    /// The episode ended in a terminal state (success, crash, missed, left the path).
    pub terminated: Vec<bool>,
    /// The episode ran out of time or actions.
    pub truncated: Vec<bool>,
    /// The summaries of episodes that ended on this step.
    pub ended: Vec<Option<EndedEpisode>>,
}

struct SubEnv {
    episode: Episode,
    scene: Scene,
    seeds: SeedSequence,
    needs_reset: bool,
    episode_return: f64,
}

/// Outcome of one sub-environment's step.
struct SubStep {
    reward: f64,
    terminated: bool,
    truncated: bool,
    ended: Option<EndedEpisode>,
}

fn build(
    kind: WorldKind,
    config: &VectorEnvConfig,
    seed: u64,
) -> Result<(Episode, Scene), SimError> {
    let mut spec = EpisodeSpec::new(config.world(kind, seed), seed, PolicySpec::Hover);
    spec.physics_dt_s = config.physics_dt_s;
    let episode = Episode::new(&spec)?;
    let scene = Scene::new(episode.task().world(), seed, &config.vision.randomisation);
    Ok((episode, scene))
}

impl SubEnv {
    fn new(
        kind: WorldKind,
        config: &VectorEnvConfig,
        seeds: SeedSequence,
    ) -> Result<Self, SimError> {
        let (episode, scene) = build(kind, config, seeds.current())?;
        Ok(Self {
            episode,
            scene,
            seeds,
            needs_reset: false,
            episode_return: 0.0,
        })
    }

    fn step(
        &mut self,
        kind: WorldKind,
        config: &VectorEnvConfig,
        command: &Command,
    ) -> Result<SubStep, SimError> {
        let idle = SubStep {
            reward: 0.0,
            terminated: false,
            truncated: false,
            ended: None,
        };
        if self.needs_reset {
            let mut seeds = self.seeds;
            seeds.advance();
            *self = Self::new(kind, config, seeds)?;
            return Ok(idle);
        }
        let before = goal_distance(&self.episode);
        let result = self.episode.step(command)?;
        let after = goal_distance(&self.episode);
        let reward = config.reward.step_reward(before, after, result.done);
        self.episode_return += reward;
        let Some(outcome) = result.done else {
            return Ok(SubStep { reward, ..idle });
        };
        self.needs_reset = true;
        Ok(SubStep {
            reward,
            terminated: outcome != Outcome::Timeout,
            truncated: outcome == Outcome::Timeout,
            ended: Some(EndedEpisode {
                summary: self.episode.summary(),
                episode_return: self.episode_return,
            }),
        })
    }
}

/// `num_envs` episodes of one world family, stepped and rendered together.
pub struct VectorEnv {
    kind: WorldKind,
    config: VectorEnvConfig,
    space: ActionSpace,
    renderer: Renderer,
    envs: Vec<SubEnv>,
    /// Whether `reset` has run: the first reset without seeds flies the constructor's seeds.
    started: bool,
}

impl VectorEnv {
    /// `num_envs` sub-environments of `kind`; sub-environment `i` starts at seed `seed + i`.
    pub fn new(
        kind: WorldKind,
        config: VectorEnvConfig,
        num_envs: usize,
        seed: u64,
    ) -> Result<Self, VectorEnvError> {
        Self::with_renderer(kind, config, num_envs, seed, Renderer::new()?)
    }

    /// Like [`VectorEnv::new`], on a given renderer.
    pub fn with_renderer(
        kind: WorldKind,
        config: VectorEnvConfig,
        num_envs: usize,
        seed: u64,
        renderer: Renderer,
    ) -> Result<Self, VectorEnvError> {
        config.validate(kind, num_envs)?;
        let arena = config.world(kind, 0).arena_config();
        let space = ActionSpace::of(kind, arena.as_ref());
        let envs = (0..num_envs as u64)
            .into_par_iter()
            .map(|i| SubEnv::new(kind, &config, SeedSequence::new(seed.wrapping_add(i))))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            kind,
            config,
            space,
            renderer,
            envs,
            started: false,
        })
    }

    /// The world family.
    pub fn kind(&self) -> WorldKind {
        self.kind
    }

    /// The settings.
    pub fn config(&self) -> &VectorEnvConfig {
        &self.config
    }

    /// Number of sub-environments.
    pub fn num_envs(&self) -> usize {
        self.envs.len()
    }

    /// The action space of one sub-environment.
    pub fn action_space(&self) -> &ActionSpace {
        &self.space
    }

    /// Image width and height, pixels.
    pub fn image_size(&self) -> (u32, u32) {
        let i = self.config.vision.intrinsics;
        (i.width, i.height)
    }

    /// The episodes in flight (privileged: for tests and tools, not for policies).
    pub fn episodes(&self) -> impl Iterator<Item = &Episode> {
        self.envs.iter().map(|e| &e.episode)
    }

    /// Starts a new episode in every sub-environment. `seeds[i] = Some(s)` starts
    /// sub-environment `i`'s seed sequence at `s`; `None` (or an empty `seeds`) takes the next
    /// seed of its sequence (on the first reset: the constructor's `seed + i`).
    pub fn reset(&mut self, seeds: &[Option<u64>]) -> Result<Observations, VectorEnvError> {
        if !seeds.is_empty() && seeds.len() != self.envs.len() {
            return Err(FieldError::new(
                "seed",
                format!(
                    "needs one seed per sub-environment ({}), got {}",
                    self.envs.len(),
                    seeds.len()
                ),
            )
            .into());
        }
        let (kind, config) = (self.kind, &self.config);
        let next: Vec<SeedSequence> = self
            .envs
            .iter()
            .enumerate()
            .map(|(i, e)| match seeds.get(i).copied().flatten() {
                Some(s) => SeedSequence::new(s),
                None if !self.started => e.seeds,
                None => {
                    let mut s = e.seeds;
                    s.advance();
                    s
                }
            })
            .collect();
        self.envs = next
            .into_par_iter()
            .map(|s| SubEnv::new(kind, config, s))
            .collect::<Result<Vec<_>, _>>()?;
        self.started = true;
        self.observe()
    }

    /// Steps every sub-environment with its row of `actions` (`num_envs x dim`, flat). A
    /// malformed action is refused before anything moves.
    pub fn step(&mut self, actions: &[f32]) -> Result<Transition, VectorEnvError> {
        let dim = self.space.dim();
        if actions.len() != self.envs.len() * dim {
            return Err(FieldError::new(
                "actions",
                format!(
                    "needs shape ({}, {dim}), got {} numbers",
                    self.envs.len(),
                    actions.len()
                ),
            )
            .into());
        }
        let commands = actions
            .chunks(dim)
            .enumerate()
            .map(|(i, row)| self.space.command(i, row))
            .collect::<Result<Vec<_>, _>>()?;
        let (kind, config) = (self.kind, &self.config);
        let steps = self
            .envs
            .par_iter_mut()
            .zip(commands.par_iter())
            .map(|(e, c)| e.step(kind, config, c))
            .collect::<Result<Vec<_>, _>>()?;
        let observations = self.observe()?;
        let mut t = Transition {
            observations,
            rewards: Vec::with_capacity(steps.len()),
            terminated: Vec::with_capacity(steps.len()),
            truncated: Vec::with_capacity(steps.len()),
            ended: Vec::with_capacity(steps.len()),
        };
        for s in steps {
            t.rewards.push(s.reward as f32);
            t.terminated.push(s.terminated);
            t.truncated.push(s.truncated);
            t.ended.push(s.ended);
        }
        Ok(t)
    }

    /// Renders every sub-environment's view and gathers the batch.
    fn observe(&mut self) -> Result<Observations, VectorEnvError> {
        let c = &self.config.vision;
        let views: Vec<ViewRequest<'_>> = self
            .envs
            .iter()
            .map(|e| ViewRequest {
                scene: &e.scene,
                camera: e.episode.camera(c.intrinsics, &c.mount),
            })
            .collect();
        let frames = self.renderer.render(&views)?;
        let pixels = (c.intrinsics.width * c.intrinsics.height) as usize;
        let n = self.envs.len();
        let mut obs = Observations {
            rgb: Vec::with_capacity(n * pixels * 3),
            mask: self.config.mask.then(|| Vec::with_capacity(n * pixels)),
            depth: self.config.depth.then(|| Vec::with_capacity(n * pixels)),
            state: Vec::with_capacity(n * STATE_NAMES.len()),
            instructions: Vec::new(),
        };
        for (e, f) in self.envs.iter().zip(&frames) {
            obs.rgb.extend_from_slice(&f.rgb);
            if let Some(mask) = obs.mask.as_mut() {
                mask.extend(f.ids.iter().map(|&id| class_value(e.scene.class_of(id))));
            }
            if let Some(depth) = obs.depth.as_mut() {
                depth.extend_from_slice(&f.depth);
            }
            let o = e.episode.observation();
            let p = o.pose;
            obs.state.extend(
                [
                    p.position[0],
                    p.position[1],
                    p.position[2],
                    p.yaw,
                    p.pitch,
                    p.roll,
                    o.velocity[0],
                    o.velocity[1],
                    o.velocity[2],
                    o.angular_velocity[0],
                    o.angular_velocity[1],
                    o.angular_velocity[2],
                    o.t,
                ]
                .map(|v| v as f32),
            );
            if let Some(text) = o.instruction {
                obs.instructions.push(text);
            }
        }
        Ok(obs)
    }
}

#[cfg(test)]
mod tests;
