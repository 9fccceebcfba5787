//! Episodes with image observations: every episode's first-person view rendered in one batch,
//! and a pipelined loop that steps one half of the episodes on the CPU while the other half
//! renders.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use aviary_proto::EpisodeSpec;

use crate::error::SimError;
use crate::render::{
    Camera, Frame, Intrinsics, Mount, Randomisation, RenderError, Renderer, Scene, ViewRequest,
};

use super::core::{Command, Episode};

/// The camera every episode carries and how its scenes are randomised.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
#[schema(default)]
pub struct VisionConfig {
    /// Image size and field of view (drif's 128x96 at 84 degrees by default).
    pub intrinsics: Intrinsics,
    /// Camera placement on the body.
    pub mount: Mount,
    /// Domain randomisation of each episode's scene (seeded by the episode seed).
    pub randomisation: Randomisation,
}

/// Errors of image episodes.
#[derive(Debug, thiserror::Error)]
pub enum VisionError {
    /// The simulator failed.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// Rendering failed.
    #[error(transparent)]
    Render(#[from] RenderError),
    /// A policy broke its contract (e.g. returned the wrong number of commands).
    #[error("policy: {0}")]
    Policy(String),
}

impl Episode {
    /// The body-mounted camera at the current state.
    pub fn camera(&self, intrinsics: Intrinsics, mount: &Mount) -> Camera {
        let s = self.quadrotor().state();
        Camera::on_body(intrinsics, mount, s.position, s.attitude)
    }
}

/// Chooses commands from the episode and its latest frame.
pub trait ImagePolicy: Send {
    /// The command for `episode`, seeing `frame`.
    fn act(&mut self, episode: &Episode, frame: &Frame) -> Command;
}

/// Chooses commands for many episodes at once (so a network can run one batch per step).
pub trait BatchImagePolicy {
    /// One command per entry: `episodes[i]` (index `ids[i]` among the batch's episodes) sees
    /// `frames[i]`. Only episodes still flying are passed.
    fn act_batch(&mut self, ids: &[usize], episodes: &[&Episode], frames: &[Frame])
    -> Vec<Command>;
}

/// Episodes stepped in lock step with a rendered frame per episode per step.
pub struct ImageEpisodes {
    episodes: Vec<Episode>,
    scenes: Vec<Scene>,
    config: VisionConfig,
}

impl ImageEpisodes {
    /// One episode (and its scene) per spec.
    pub fn new(specs: &[EpisodeSpec], config: VisionConfig) -> Result<Self, VisionError> {
        let episodes = specs
            .par_iter()
            .map(Episode::new)
            .collect::<Result<Vec<_>, _>>()?;
        let scenes = episodes
            .iter()
            .map(|e| Scene::new(e.task().world(), e.spec().seed, &config.randomisation))
            .collect();
        Ok(Self {
            episodes,
            scenes,
            config,
        })
    }

    /// Already-built episodes (e.g. with tasks loaded from an instruction file), each with
    /// the scene of its world and seed.
    pub fn from_episodes(episodes: Vec<Episode>, config: VisionConfig) -> Self {
        let scenes = episodes
            .iter()
            .map(|e| Scene::new(e.task().world(), e.spec().seed, &config.randomisation))
            .collect();
        Self {
            episodes,
            scenes,
            config,
        }
    }

    /// The episodes, by value (after flying them).
    pub fn into_episodes(self) -> Vec<Episode> {
        self.episodes
    }

    /// The episodes.
    pub fn episodes(&self) -> &[Episode] {
        &self.episodes
    }

    /// Whether every episode has ended.
    pub fn all_done(&self) -> bool {
        self.episodes.iter().all(|e| e.outcome().is_some())
    }

    fn views(&self, range: std::ops::Range<usize>) -> Vec<ViewRequest<'_>> {
        range
            .map(|i| ViewRequest {
                scene: &self.scenes[i],
                camera: self.episodes[i].camera(self.config.intrinsics, &self.config.mount),
            })
            .collect()
    }

    /// Renders every episode's current view in one batch.
    pub fn observe(&self, renderer: &mut Renderer) -> Result<Vec<Frame>, VisionError> {
        Ok(renderer.render(&self.views(0..self.episodes.len()))?)
    }

    /// Runs until every episode ends: each step renders all views, then steps all episodes in
    /// parallel with the policies' commands.
    pub fn run(
        &mut self,
        renderer: &mut Renderer,
        policies: &mut [Box<dyn ImagePolicy>],
    ) -> Result<(), VisionError> {
        while !self.all_done() {
            let frames = self.observe(renderer)?;
            let commands: Vec<Command> = self
                .episodes
                .iter()
                .zip(policies.iter_mut())
                .zip(&frames)
                .map(|((e, p), f)| p.act(e, f))
                .collect();
            self.episodes
                .par_iter_mut()
                .zip(commands.par_iter())
                .try_for_each(|(e, c)| e.step(c).map(|_| ()))?;
        }
        Ok(())
    }

    /// Runs until every episode ends, rendering only the episodes still flying and asking
    /// `policy` for all their commands at once.
    pub fn run_batched(
        &mut self,
        renderer: &mut Renderer,
        policy: &mut dyn BatchImagePolicy,
    ) -> Result<(), VisionError> {
        loop {
            let active: Vec<usize> = (0..self.episodes.len())
                .filter(|&i| self.episodes[i].outcome().is_none())
                .collect();
            if active.is_empty() {
                return Ok(());
            }
            let views: Vec<ViewRequest<'_>> = active
                .iter()
                .map(|&i| ViewRequest {
                    scene: &self.scenes[i],
                    camera: self.episodes[i].camera(self.config.intrinsics, &self.config.mount),
                })
                .collect();
            let frames = renderer.render(&views)?;
            let refs: Vec<&Episode> = active.iter().map(|&i| &self.episodes[i]).collect();
            let commands = policy.act_batch(&active, &refs, &frames);
            if commands.len() != active.len() {
                return Err(VisionError::Policy(format!(
                    "{} commands for {} episodes",
                    commands.len(),
                    active.len()
                )));
            }
            let mut flying: Vec<&mut Episode> = self
                .episodes
                .iter_mut()
                .filter(|e| e.outcome().is_none())
                .collect();
            flying
                .par_iter_mut()
                .zip(commands.par_iter())
                .try_for_each(|(e, c)| e.step(c).map(|_| ()))?;
        }
    }

    /// The scene of episode `i` (object classes, lighting).
    pub fn scene(&self, i: usize) -> Option<&Scene> {
        self.scenes.get(i)
    }

    /// Like [`ImageEpisodes::run`], but double-buffered: while one half of the episodes
    /// renders, the other half steps on the CPU. Results are identical to `run` (each
    /// episode's frames depend only on its own state).
    pub fn run_pipelined(
        &mut self,
        renderer: &mut Renderer,
        policies: &mut [Box<dyn ImagePolicy>],
    ) -> Result<(), VisionError> {
        let n = self.episodes.len();
        if n < 2 {
            return self.run(renderer, policies);
        }
        let mid = n / 2;
        let halves = [0..mid, mid..n];
        // Frames of each half, rendered before that half steps.
        let mut pending = Some(renderer.submit(&self.views(halves[0].clone()))?);
        let mut half = 0;
        while !self.all_done() {
            let frames = match pending.take() {
                Some(p) => renderer.wait(p)?,
                None => renderer.render(&self.views(halves[half].clone()))?,
            };
            // Start rendering the other half, then step this one while it renders.
            let other = 1 - half;
            pending = Some(renderer.submit(&self.views(halves[other].clone()))?);
            let range = halves[half].clone();
            let commands: Vec<Command> = self.episodes[range.clone()]
                .iter()
                .zip(policies[range.clone()].iter_mut())
                .zip(&frames)
                .map(|((e, p), f)| p.act(e, f))
                .collect();
            self.episodes[range]
                .par_iter_mut()
                .zip(commands.par_iter())
                .try_for_each(|(e, c)| e.step(c).map(|_| ()))?;
            half = other;
        }
        if let Some(p) = pending.take() {
            renderer.wait(p)?;
        }
        Ok(())
    }
}
