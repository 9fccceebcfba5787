//! Live flights (`/v1/flights`): a trained PVN2 flying one instruction in one layout, or a
//! trained orchard student approaching the fruit of one episode, while a client watches,
//! decision by decision; and the layouts (`/v1/layouts`) a client offers to talk about.
//! Positions are world ENU metres, headings radians (0 facing east).

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use crate::pose::Pose;
use crate::world::{OrchardScenario, WorldKind};

/// Where the instruction of a flight comes from.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "kebab-case")]
pub enum InstructionFrom {
    /// The request's `instruction`: no ground-truth path, so the flight is described, not
    /// scored.
    #[default]
    Typed,
    /// The layout's generated instruction, with its ground-truth path: the summary has
    /// success and EMD.
    Generated,
}

/// How fast a flight is flown.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "kebab-case")]
pub enum FlightSpeed {
    /// One decision per action period of sim time (0.5 s in the arenas): for watching.
    #[default]
    RealTime,
    /// As fast as the machine flies it.
    Max,
}

/// A start pose on the arena floor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct StartPose {
    /// East, metres.
    pub x: f64,
    /// North, metres.
    pub y: f64,
    /// Heading, radians (0 facing east, counter-clockwise positive).
    pub yaw: f64,
}

/// `POST /v1/flights`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct FlightRequest {
    /// A finished `pvn2-supervised` or `pvn2-sureal` job (plain or few-shot PVN2), or a
    /// finished `orchard-imitation` or `orchard-dagger` job (then `scenario` and `seed` say
    /// what it flies, and the instruction fields must be left out).
    pub job: String,
    /// One of the job's Stage 1 checkpoints (`stage1-step-N`, as `GET
    /// /v1/jobs/{id}/checkpoints` lists them), flown with the job's Stage 2; default: the
    /// networks the job finished with.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub checkpoint: Option<String>,
    /// The arena family (default `arena-cage`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub world: Option<WorldKind>,
    /// The generated layout (default 0; `GET /v1/layouts` shows it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub layout_seed: Option<u64>,
    /// The instruction (1-500 characters), unless `instruction_from` is `generated`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(max_length = 500)]
    pub instruction: Option<String>,
    /// `typed` (default: `instruction`) or `generated` (the layout's own instruction).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub instruction_from: Option<InstructionFrom>,
    /// Where the drone starts (default: where the layout's generated instruction starts).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start: Option<StartPose>,
    /// Most decisions before the flight times out (1-1000; default the arena's horizon).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = 1, maximum = 1000)]
    pub max_actions: Option<u32>,
    /// `real-time` (default) or `max`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speed: Option<FlightSpeed>,
    /// An orchard job's scenario: `head-on` (default), `hidden` or `no-fruit`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scenario: Option<OrchardScenario>,
    /// An orchard job's episode seed (default 0): the same scenario and seed give the same
    /// tree, fruit and start as `aviary eval orchard`'s episode of that seed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
}

/// A flight's state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "kebab-case")]
pub enum FlightState {
    /// Flying (or loading the networks).
    Running,
    /// Ended by the policy or the episode (stopped, timed out, crashed).
    Finished,
    /// Stopped by `DELETE`, or by its watcher disconnecting.
    Cancelled,
    /// Could not fly (the error says why).
    Failed,
}

impl FlightState {
    /// Whether the flight has ended.
    pub fn is_terminal(self) -> bool {
        self != FlightState::Running
    }
}

/// A landmark of a layout.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct LayoutLandmark {
    /// Catalogue name.
    pub name: String,
    /// Phrases that refer to it ("the planter").
    pub phrases: Vec<String>,
    /// Base centre `[x, y]`, metres.
    pub position: [f64; 2],
    /// Footprint radius, metres.
    pub radius_m: f64,
}

/// `GET /v1/layouts`: a generated layout, what there is to talk about in it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Layout {
    /// The arena family.
    pub world: WorldKind,
    /// The layout's seed.
    pub seed: u64,
    /// The arena's lower corner `[x, y]`, metres.
    pub min: [f64; 2],
    /// The arena's upper corner `[x, y]`, metres.
    pub max: [f64; 2],
    /// Its landmarks.
    pub landmarks: Vec<LayoutLandmark>,
    /// The layout's generated instruction (what `instruction_from: generated` flies).
    pub generated_instruction: String,
    /// That instruction's ground-truth path, `[x, y]` metres.
    pub generated_path: Vec<[f64; 2]>,
    /// Where that instruction starts.
    pub start: StartPose,
    /// The rendered top-down map, a PNG in base64: north up, east right, covering `min` to
    /// `max` exactly.
    pub top_down_png: String,
}

/// A landmark the instruction names and how far from it the drone ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct NamedLandmark {
    /// Catalogue name.
    pub name: String,
    /// Distance from the drone's final position to the landmark's base centre, metres.
    pub distance_m: f64,
}

/// How a flight ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct FlightSummary {
    /// `stopped` (the policy stopped), `timed-out`, `crashed`, `left-path` (a generated
    /// instruction's corridor) or `cancelled`; an orchard flight: `reached` (the pre-grasp
    /// pose), `timed-out`, `crashed`, `left-area` or `cancelled`.
    pub ended: String,
    /// Decisions the policy took (the stop a cancel or the action limit adds is not one).
    pub decisions: usize,
    /// Sim time flown, seconds.
    pub sim_time_s: f64,
    /// Where the drone ended.
    pub final_pose: Pose,
    /// Length of the flown path, metres.
    pub path_length_m: f64,
    /// Landmarks of the layout the instruction names, with their distances at the end.
    pub landmarks: Vec<NamedLandmark>,
    /// Words of the instruction the policy's vocabulary does not know (they flew as the
    /// unknown token).
    pub unknown_words: Vec<String>,
    /// Stopped within the success radius of the goal (only with a ground-truth path); an
    /// orchard flight: reached the pre-grasp pose (only with fruit).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub success: Option<bool>,
    /// Earth mover's distance between flown and ground-truth paths, metres (only with a
    /// ground-truth path).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub emd_m: Option<f64>,
    /// Distance from the final position to the goal, metres (only with a ground-truth path).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stop_distance_m: Option<f64>,
    /// An orchard flight: distance from the final position to the pre-grasp position,
    /// metres (only with fruit).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fruit_distance_m: Option<f64>,
    /// An orchard flight: whether the fruit showed in any frame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fruit_seen: Option<bool>,
}

/// A live flight.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Flight {
    /// Flight id.
    pub id: String,
    /// The job whose policy flies.
    pub job: String,
    /// The checkpoint flown (`final`: the networks the job finished with).
    pub checkpoint: String,
    /// State.
    pub state: FlightState,
    /// The world family (`orchard` for an orchard job's flight).
    pub world: WorldKind,
    /// The layout's seed (an orchard flight: its episode seed).
    pub layout_seed: u64,
    /// The orchard scenario (orchard flights only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scenario: Option<OrchardScenario>,
    /// The instruction flown (empty for an orchard flight).
    pub instruction: String,
    /// Where it came from.
    pub instruction_from: InstructionFrom,
    /// The ground-truth path of a generated instruction, `[x, y]` metres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ground_truth_path: Option<Vec<[f64; 2]>>,
    /// Where the drone started.
    pub start: StartPose,
    /// Most decisions.
    pub max_actions: u32,
    /// Pace.
    pub speed: FlightSpeed,
    /// When it was created, milliseconds since the Unix epoch.
    pub created_ms: u64,
    /// How it ended (terminal states but `failed`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub summary: Option<FlightSummary>,
    /// Why it failed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

/// The action of a decision.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct FlightAction {
    /// Forward speed, m/s (an orchard flight: of its first waypoint).
    pub v: f64,
    /// Yaw rate, rad/s (an orchard flight: of its first waypoint).
    pub w: f64,
    /// Stage 2's probability of stopping now (0 for an orchard flight).
    pub p_stop: f32,
    /// Whether the drone stops here.
    pub stop: bool,
    /// An orchard flight: the waypoints flown, body-frame (FLU) increments `[dx, dy, dz,
    /// dyaw]` in metres and radians, one per `waypoint_period_s`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub waypoints: Option<Vec<[f64; 4]>>,
    /// Seconds between those waypoints.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub waypoint_period_s: Option<f64>,
    /// An orchard flight: which rule chose the action: `network` (the classifier's
    /// waypoints), `hold` (the last ones, through a short mask dropout), `search` (yaw in
    /// place, the mask is empty) or `hover` (the mask is too large).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mode: Option<String>,
}

/// Stage 1's distributions at a decision, on the flight's global map: `cells` x `cells`
/// row-major, row 0 at `origin`'s y, column 0 at its x, each cell `side_m / cells` metres.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct FlightVisitation {
    /// Cells across the map.
    pub cells: usize,
    /// The map's lower corner `[x, y]`, metres.
    pub origin: [f64; 2],
    /// The map's side, metres.
    pub side_m: f64,
    /// Trajectory-visitation probability per cell.
    pub trajectory: Vec<f32>,
    /// Goal probability per cell.
    pub goal: Vec<f32>,
    /// P(the trajectory leaves the observed region), P(the goal is outside it).
    pub outside: [f32; 2],
}

/// One decision of a flight (`GET /v1/flights/{id}/events`, `"type": "decision"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct FlightDecision {
    /// Decision number, from 0.
    pub index: usize,
    /// Sim time, seconds.
    pub t: f64,
    /// The drone's pose when it decided.
    pub pose: Pose,
    /// What it decided.
    pub action: FlightAction,
    /// The first-person frame it saw, a PNG in base64.
    pub frame_png: String,
    /// Stage 1's predicted distributions (PVN2 flights).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub visitation: Option<FlightVisitation>,
    /// The U-Net's fruit mask of the frame, a greyscale PNG in base64 at the frame's size
    /// (orchard flights).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mask_png: Option<String>,
}

/// An event of a flight's stream: every decision in order, then the summary (or an error).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(tag = "type", rename_all = "kebab-case")]
pub enum FlightEvent {
    /// A decision.
    Decision(FlightDecision),
    /// The end: the flight's state and summary.
    Summary {
        /// `finished` or `cancelled`.
        state: FlightState,
        /// How it ended.
        summary: FlightSummary,
    },
    /// The flight failed.
    Error {
        /// Why.
        message: String,
    },
}
