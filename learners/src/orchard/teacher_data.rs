//! Teacher demonstrations: the searching DDP teacher flies rendered orchard episodes in
//! batches; every recorded step becomes a sample (rendered frame, exact fruit mask, the
//! teacher's three waypoints). The teacher counts the fruit as seen once a rendered pixel of
//! it shows, which is what a camera-only student could know.

use aviary_proto::{Action, EpisodeSpec, OrchardScenario, PolicySpec, WorldSpec};
use aviary_sim::episode::vision::{BatchImagePolicy, ImageEpisodes, VisionConfig};
use aviary_sim::episode::{Command, Episode, Task};
use aviary_sim::experts::searching_teacher::LABEL_PERIOD_S;
use aviary_sim::experts::{SearchingTeacher, SearchingTeacherParams};
use aviary_sim::render::{Frame, Renderer};

use crate::LearnError;

use super::sample::{Sample, frame_sample, waypoints_of};

/// The fruit's object id in an episode, if it has one.
pub fn fruit_id(ep: &Episode) -> Option<u32> {
    match ep.task() {
        Task::Orchard(o) => o.orchard.fruit.map(|f| f.object_id),
        Task::Arena(_) => None,
    }
}

/// Whether the fruit shows in `frame` (at least one rendered pixel).
pub fn fruit_visible(frame: &Frame, fruit: Option<u32>) -> bool {
    fruit.is_some_and(|id| frame.pixels_of(id) > 0)
}

/// An orchard episode spec.
pub fn orchard_spec(scenario: OrchardScenario, seed: u64) -> EpisodeSpec {
    EpisodeSpec::new(WorldSpec::orchard(scenario), seed, PolicySpec::Hover)
}

/// The searching teacher flying a batch of rendered episodes, recording samples when asked.
/// Evaluation flies it without recording: the privileged upper bound a student is measured
/// against.
pub struct TeacherBatch {
    teachers: Vec<SearchingTeacher>,
    /// Record every this many steps; 0 records nothing.
    record_every: u32,
    samples: Vec<Sample>,
}

impl TeacherBatch {
    /// A teacher for each of `episodes` episodes that records a sample every `record_every`
    /// steps (0: none).
    pub fn new(episodes: usize, params: &SearchingTeacherParams, record_every: u32) -> Self {
        Self {
            teachers: (0..episodes)
                .map(|_| SearchingTeacher::new(params.clone()))
                .collect(),
            record_every,
            samples: Vec::new(),
        }
    }
}

impl BatchImagePolicy for TeacherBatch {
    fn act_batch(
        &mut self,
        ids: &[usize],
        episodes: &[&Episode],
        frames: &[Frame],
    ) -> Vec<Command> {
        let mut out = Vec::with_capacity(ids.len());
        for ((&i, ep), frame) in ids.iter().zip(episodes).zip(frames) {
            let fruit = fruit_id(ep);
            let visible = fruit_visible(frame, fruit);
            let (reference, increments) = self.teachers[i].act(ep, visible);
            if self.record_every > 0
                && ep.steps().is_multiple_of(self.record_every)
                && let Some(waypoints) = waypoints_of(&increments)
            {
                let (rgb, mask) = frame_sample(frame, fruit);
                self.samples.push(Sample {
                    rgb,
                    mask,
                    waypoints,
                    seen: self.teachers[i].seen(),
                    seed: ep.spec().seed,
                });
            }
            out.push(Command::Reference {
                reference,
                label: Action::Waypoints {
                    increments,
                    period_s: LABEL_PERIOD_S,
                },
            });
        }
        out
    }
}

/// What one batch of teacher episodes produced.
#[derive(Debug, Clone, Default)]
pub struct TeacherBatchResult {
    /// The recorded samples, episode by episode in step order.
    pub samples: Vec<Sample>,
    /// Episodes whose teacher reached the pre-grasp pose.
    pub successes: usize,
    /// Episodes flown.
    pub episodes: usize,
}

/// Flies the teacher on `specs` (one rendered batch) and records its samples.
pub fn record_teacher(
    renderer: &mut Renderer,
    specs: &[EpisodeSpec],
    vision: &VisionConfig,
    params: &SearchingTeacherParams,
    record_every: usize,
) -> Result<TeacherBatchResult, LearnError> {
    let mut eps = ImageEpisodes::new(specs, vision.clone()).map_err(sim_err)?;
    let every = u32::try_from(record_every.max(1)).unwrap_or(u32::MAX);
    let mut policy = TeacherBatch::new(specs.len(), params, every);
    eps.run_batched(renderer, &mut policy).map_err(sim_err)?;
    let successes = eps
        .episodes()
        .iter()
        .filter(|e| e.summary().success)
        .count();
    // Keep each episode's samples together (the batch interleaves them by step).
    let mut samples = policy.samples;
    samples.sort_by_key(|s| s.seed);
    Ok(TeacherBatchResult {
        samples,
        successes,
        episodes: specs.len(),
    })
}

/// A simulator or renderer error as a learner error.
pub fn sim_err(e: impl std::fmt::Display) -> LearnError {
    LearnError::Sim(e.to_string())
}
