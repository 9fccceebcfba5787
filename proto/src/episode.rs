//! Episode specifications, records and summaries.

use serde::{Deserialize, Serialize};

use crate::action::Action;
use crate::pose::{Point2, Pose};
use crate::world::{ObjectInfo, WorldSpec};

/// Who flies the drone.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum PolicySpec {
    /// The task's privileged expert: drif's carrot planner in arenas, the DDP teacher in the
    /// orchard.
    #[default]
    Expert,
    /// Hover in place (a baseline that never moves).
    Hover,
}

/// Everything needed to reproduce an episode bit for bit on one machine.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpisodeSpec {
    /// The world to build.
    pub world: WorldSpec,
    /// Seed of the world layout, instruction, start pose and every random choice after.
    pub seed: u64,
    /// The policy that flies.
    #[serde(default)]
    pub policy: PolicySpec,
    /// Physics step, seconds (fixed; independent of wall-clock pace).
    #[serde(default = "default_physics_dt")]
    pub physics_dt_s: f64,
    /// Sim time between recorded trajectory samples, seconds.
    #[serde(default = "default_record_period")]
    pub record_period_s: f64,
}

fn default_physics_dt() -> f64 {
    0.002
}

fn default_record_period() -> f64 {
    0.1
}

impl EpisodeSpec {
    /// A spec with default physics and recording settings.
    pub fn new(world: WorldSpec, seed: u64, policy: PolicySpec) -> Self {
        Self {
            world,
            seed,
            policy,
            physics_dt_s: default_physics_dt(),
            record_period_s: default_record_period(),
        }
    }
}

/// Why an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "kebab-case")]
pub enum Outcome {
    /// The task was completed (stopped at the goal / reached the pre-grasp pose).
    Success,
    /// The drone touched the ground or a solid object.
    Crash,
    /// The time or action limit ran out.
    Timeout,
    /// The drone strayed too far from the ground-truth path (arena) or the work area (orchard).
    LeftPath,
    /// The policy stopped, but away from the goal.
    Missed,
}

impl Outcome {
    /// The JSON spelling.
    pub fn as_str(&self) -> &'static str {
        match self {
            Outcome::Success => "success",
            Outcome::Crash => "crash",
            Outcome::Timeout => "timeout",
            Outcome::LeftPath => "left-path",
            Outcome::Missed => "missed",
        }
    }
}

/// The result of one episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct EpisodeSummary {
    /// Why it ended.
    pub outcome: Outcome,
    /// `outcome == success`.
    pub success: bool,
    /// Actions taken.
    pub steps: u32,
    /// Physics steps integrated.
    pub physics_steps: u64,
    /// Simulated time, seconds.
    pub sim_time_s: f64,
    /// World family (`arena-cage`, ...).
    pub world: String,
    /// Episode seed.
    pub seed: u64,
    /// Orchard scenario, when the world is an orchard.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub scenario: Option<String>,
    /// Pose at the end.
    pub final_pose: Pose,
    /// Goal pose (arena: goal position at flight height; orchard: pre-grasp pose).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub goal: Option<Pose>,
    /// Distance from the final position to the goal, metres (ground plane in arenas, 3-D in
    /// the orchard).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub goal_distance_m: Option<f64>,
    /// Length of the flown path, metres.
    pub path_length_m: f64,
    /// Instruction text (arenas).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub instruction: Option<String>,
    /// Whether the goal was within the camera's horizontal field of view at the start.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub goal_visible: Option<bool>,
    /// Earth mover's distance between flown and ground-truth paths, metres (arenas).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub emd_m: Option<f64>,
    /// Fraction of the fruit hidden from the start viewpoint, 0..1 (orchard with fruit).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub occlusion: Option<f64>,
    /// Angle swept around the target tree's axis, radians (orchard).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub angular_coverage_rad: Option<f64>,
    /// Name of the object hit, when the outcome is a crash.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub collided_with: Option<String>,
}

/// One recorded state along an episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrajectorySample {
    /// Sim time, seconds.
    pub t: f64,
    /// Pose (world frame).
    pub pose: Pose,
    /// Velocity in the world frame, m/s.
    pub velocity: [f64; 3],
    /// Body angular rate (FLU), rad/s.
    pub angular_velocity: [f64; 3],
}

/// A whole episode as written by `aviary episode --out`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRecord {
    /// The spec that reproduces it.
    pub spec: EpisodeSpec,
    /// The result.
    pub summary: EpisodeSummary,
    /// The world's objects.
    pub objects: Vec<ObjectInfo>,
    /// Ground-truth path on the ground plane (arenas), metres.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ground_truth_path: Option<Vec<Point2>>,
    /// Recorded states, every `spec.record_period_s`.
    pub trajectory: Vec<TrajectorySample>,
    /// The actions taken, one per step, with the sim time each was issued at.
    pub actions: Vec<TimedAction>,
}

/// An action and the sim time it was issued.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TimedAction {
    /// Sim time, seconds.
    pub t: f64,
    /// The action.
    pub action: Action,
}
