//! World specifications: which world to build and how.

use serde::{Deserialize, Serialize};

use crate::pose::Point3;

/// The built-in world families, spelled as on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "kebab-case")]
pub enum WorldKind {
    /// drif's physical drone cage: 4.7 m square, 5-8 landmarks from 15.
    ArenaCage,
    /// drif's large simulated world: 50 m square, 6-13 landmarks from 63.
    ArenaLarge,
    /// Rows of orange trees; the task is to reach a pre-grasp pose in front of one fruit.
    Orchard,
}

impl WorldKind {
    /// The command-line spelling (`arena-cage`, `arena-large`, `orchard`).
    pub fn as_str(&self) -> &'static str {
        match self {
            WorldKind::ArenaCage => "arena-cage",
            WorldKind::ArenaLarge => "arena-large",
            WorldKind::Orchard => "orchard",
        }
    }

    /// Parses the command-line spelling.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "arena-cage" => Some(WorldKind::ArenaCage),
            "arena-large" => Some(WorldKind::ArenaLarge),
            "orchard" => Some(WorldKind::Orchard),
            _ => None,
        }
    }

    /// Whether this is one of the landmark arenas (the instruction-following task).
    pub fn is_arena(&self) -> bool {
        matches!(self, WorldKind::ArenaCage | WorldKind::ArenaLarge)
    }
}

/// Orchard episode scenarios (the thesis's evaluation split).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default, utoipa::ToSchema,
)]
#[serde(rename_all = "kebab-case")]
pub enum OrchardScenario {
    /// The fruit faces the drone's start and is visible from it.
    #[default]
    HeadOn,
    /// The fruit is behind leaves or on the far side of the canopy.
    Hidden,
    /// The target tree carries no fruit (tests search behaviour).
    NoFruit,
}

impl OrchardScenario {
    /// The command-line spelling.
    pub fn as_str(&self) -> &'static str {
        match self {
            OrchardScenario::HeadOn => "head-on",
            OrchardScenario::Hidden => "hidden",
            OrchardScenario::NoFruit => "no-fruit",
        }
    }

    /// Parses the command-line spelling.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "head-on" => Some(OrchardScenario::HeadOn),
            "hidden" => Some(OrchardScenario::Hidden),
            "no-fruit" => Some(OrchardScenario::NoFruit),
            _ => None,
        }
    }
}

/// Which landmarks an arena draws from. Few-shot grounding splits objects by name: the
/// held-out novel objects appear only in `unseen` arenas.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "kebab-case")]
pub enum LandmarkSet {
    /// The first `landmark_pool` catalogue entries.
    #[default]
    Catalogue,
    /// The first `landmark_pool` catalogue entries and the novel objects of the training
    /// split (the objects a few-shot model may be trained on).
    Seen,
    /// The held-out novel objects only: objects no training run has seen.
    Unseen,
}

impl LandmarkSet {
    /// The JSON and command-line spelling.
    pub fn as_str(&self) -> &'static str {
        match self {
            LandmarkSet::Catalogue => "catalogue",
            LandmarkSet::Seen => "seen",
            LandmarkSet::Unseen => "unseen",
        }
    }
}

/// Parameters of a landmark arena. Presets come from [`ArenaConfig::cage`] and
/// [`ArenaConfig::large`]; every field is a tunable default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArenaConfig {
    /// Side of the square arena, metres; the arena spans `[0, size_m]` in x and y.
    pub size_m: f64,
    /// Landmarks are drawn from the first `landmark_pool` entries of the catalogue.
    pub landmark_pool: usize,
    /// Which objects besides (or instead of) the catalogue's prefix: see [`LandmarkSet`].
    #[serde(default)]
    pub landmark_set: LandmarkSet,
    /// Fewest landmarks in a layout.
    pub landmarks_min: usize,
    /// Most landmarks in a layout.
    pub landmarks_max: usize,
    /// Scale applied to every catalogue landmark's dimensions (1.0 = cage-sized objects).
    pub landmark_scale: f64,
    /// Smallest edge-to-edge gap between two landmark footprints, and between a footprint
    /// and the arena boundary, metres.
    pub min_gap_m: f64,
    /// Height at which the velocity controller holds the drone, metres.
    pub flight_height_m: f64,
    /// Largest forward speed an action may command, m/s.
    pub max_forward_speed: f64,
    /// Largest yaw rate magnitude an action may command, rad/s.
    pub max_yaw_rate: f64,
    /// Sim time between actions, seconds.
    pub action_period_s: f64,
    /// Episode length limit in actions.
    pub horizon_actions: u32,
    /// The episode ends when the drone is farther than this from the ground-truth path, metres.
    pub left_path_m: f64,
    /// Success when the drone stops within this fraction of `size_m` of the goal.
    pub success_fraction: f64,
    /// Fewest instruction segments merged into one episode.
    pub segments_min: usize,
    /// Most instruction segments merged into one episode.
    pub segments_max: usize,
    /// Which way the drone faces at the start of a generated instruction.
    #[serde(default)]
    pub start_heading: StartHeading,
    /// With `along-path`: the start yaw is the path's first direction plus a uniform draw in
    /// `[-noise, noise]`, degrees.
    #[serde(default = "default_start_heading_noise_deg")]
    pub start_heading_noise_deg: f64,
}

/// The default of [`ArenaConfig::start_heading_noise_deg`].
fn default_start_heading_noise_deg() -> f64 {
    DEFAULT_START_HEADING_NOISE_DEG
}

/// The start-yaw noise of the `along-path` presets, degrees: small enough that a first target
/// straight ahead stays "straight" in the words (the generator calls bearings under 20 degrees
/// straight).
pub const DEFAULT_START_HEADING_NOISE_DEG: f64 = 15.0;

/// How a generated instruction's drone is oriented at the start.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "kebab-case")]
pub enum StartHeading {
    /// Facing along the first step of the ground-truth path, with a little noise (drif's
    /// template data: `start_dir = curve[1] - curve[0]`).
    #[default]
    AlongPath,
    /// A uniformly random yaw: the goal often starts out of view and the instruction says
    /// which way to turn (the harder variant, where exploration matters).
    Random,
}

impl StartHeading {
    /// The JSON and command-line spelling.
    pub fn as_str(&self) -> &'static str {
        match self {
            StartHeading::AlongPath => "along-path",
            StartHeading::Random => "random",
        }
    }

    /// Parses the command-line spelling.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "along-path" => Some(StartHeading::AlongPath),
            "random" => Some(StartHeading::Random),
            _ => None,
        }
    }
}

impl ArenaConfig {
    /// drif's drone cage (REFERENCE.md A): 4.7 m, 5-8 of 15 landmarks, 0.7 m flight height,
    /// v <= 0.7 m/s, |w| <= 1 rad/s, one action per 0.5 s, 50 actions, 2 m path tolerance.
    pub fn cage() -> Self {
        Self {
            size_m: 4.7,
            landmark_pool: 15,
            landmark_set: LandmarkSet::Catalogue,
            landmarks_min: 5,
            landmarks_max: 8,
            landmark_scale: 1.0,
            min_gap_m: 0.35,
            flight_height_m: 0.7,
            max_forward_speed: 0.7,
            max_yaw_rate: 1.0,
            action_period_s: 0.5,
            horizon_actions: 50,
            left_path_m: 2.0,
            success_fraction: 0.1,
            segments_min: 1,
            segments_max: 2,
            start_heading: StartHeading::AlongPath,
            start_heading_noise_deg: DEFAULT_START_HEADING_NOISE_DEG,
        }
    }

    /// drif's large simulated world: 50 m, 6-13 of 63 landmarks. Objects are four times the
    /// cage's size, the drone flies higher and faster, and episodes are longer.
    pub fn large() -> Self {
        Self {
            size_m: 50.0,
            landmark_pool: 63,
            landmark_set: LandmarkSet::Catalogue,
            landmarks_min: 6,
            landmarks_max: 13,
            landmark_scale: 4.0,
            min_gap_m: 3.0,
            flight_height_m: 2.0,
            max_forward_speed: 3.0,
            max_yaw_rate: 1.0,
            action_period_s: 0.5,
            horizon_actions: 100,
            left_path_m: 8.0,
            success_fraction: 0.1,
            segments_min: 1,
            segments_max: 2,
            start_heading: StartHeading::AlongPath,
            start_heading_noise_deg: DEFAULT_START_HEADING_NOISE_DEG,
        }
    }

    /// The success radius, metres.
    pub fn success_radius_m(&self) -> f64 {
        self.success_fraction * self.size_m
    }
}

/// Parameters of an orchard world and its fruit-approach task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OrchardConfig {
    /// Number of tree rows (rows run along world x).
    pub rows: usize,
    /// Trees per row.
    pub trees_per_row: usize,
    /// Distance between rows, metres.
    pub row_spacing_m: f64,
    /// Distance between trees within a row, metres.
    pub tree_spacing_m: f64,
    /// Trunk radius, metres.
    pub trunk_radius_m: f64,
    /// Height of the canopy centre above the ground, metres.
    pub canopy_height_m: f64,
    /// Outer radius of the leafy canopy, metres (leaves are soft: they hide but do not crash).
    pub canopy_radius_m: f64,
    /// Radius of the solid canopy core (branches), metres: touching it is a crash.
    pub canopy_core_radius_m: f64,
    /// Number of leaf clusters per canopy.
    pub leaf_clusters: usize,
    /// Fruit radius, metres (an orange is ~8 cm across).
    pub fruit_radius_m: f64,
    /// Closest start distance from the target tree's axis, metres.
    pub start_distance_min_m: f64,
    /// Farthest start distance from the target tree's axis, metres.
    pub start_distance_max_m: f64,
    /// Pre-grasp stand-off: distance from the fruit centre along its outward normal, metres.
    pub standoff_m: f64,
    /// Success when the drone is this close to the pre-grasp position, metres.
    pub success_position_m: f64,
    /// Success requires the heading within this of the pre-grasp yaw, radians.
    pub success_yaw_rad: f64,
    /// Success requires the speed below this, m/s.
    pub success_speed_mps: f64,
    /// Sim time between actions (camera frames), seconds.
    pub action_period_s: f64,
    /// Episode time limit, seconds.
    pub time_limit_s: f64,
    /// The episode ends when the drone is farther than this from the target tree's axis.
    pub work_radius_m: f64,
}

impl Default for OrchardConfig {
    fn default() -> Self {
        Self {
            rows: 2,
            trees_per_row: 3,
            row_spacing_m: 5.0,
            tree_spacing_m: 3.6,
            trunk_radius_m: 0.08,
            canopy_height_m: 1.9,
            canopy_radius_m: 0.95,
            canopy_core_radius_m: 0.5,
            leaf_clusters: 46,
            fruit_radius_m: 0.04,
            start_distance_min_m: 2.6,
            start_distance_max_m: 3.4,
            standoff_m: 0.4,
            success_position_m: 0.1,
            success_yaw_rad: 0.2,
            success_speed_mps: 0.3,
            action_period_s: 0.1,
            time_limit_s: 20.0,
            work_radius_m: 6.0,
        }
    }
}

/// Which world to build. The world's layout comes from the episode seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldSpec {
    /// World family.
    pub kind: WorldKind,
    /// Orchard scenario (ignored for arenas).
    #[serde(default)]
    pub scenario: OrchardScenario,
    /// Full arena parameters; the preset of `kind` when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub arena: Option<ArenaConfig>,
    /// Full orchard parameters; the defaults when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub orchard: Option<OrchardConfig>,
}

impl WorldSpec {
    /// A spec with the preset parameters of `kind`.
    pub fn preset(kind: WorldKind) -> Self {
        Self {
            kind,
            scenario: OrchardScenario::default(),
            arena: None,
            orchard: None,
        }
    }

    /// An orchard spec with the given scenario and default parameters.
    pub fn orchard(scenario: OrchardScenario) -> Self {
        Self {
            kind: WorldKind::Orchard,
            scenario,
            arena: None,
            orchard: None,
        }
    }

    /// The arena parameters in force (explicit or preset). `None` for the orchard.
    pub fn arena_config(&self) -> Option<ArenaConfig> {
        match self.kind {
            WorldKind::ArenaCage => Some(self.arena.clone().unwrap_or_else(ArenaConfig::cage)),
            WorldKind::ArenaLarge => Some(self.arena.clone().unwrap_or_else(ArenaConfig::large)),
            WorldKind::Orchard => None,
        }
    }

    /// The orchard parameters in force. `None` for arenas.
    pub fn orchard_config(&self) -> Option<OrchardConfig> {
        match self.kind {
            WorldKind::Orchard => Some(self.orchard.clone().unwrap_or_default()),
            _ => None,
        }
    }
}

/// What a world contains, for logs and viewers: one entry per object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectInfo {
    /// Instance id, unique within the world (0 is reserved for "nothing").
    pub id: u32,
    /// Semantic class: `landmark`, `trunk`, `canopy`, `leaves`, `fruit`, `ground`.
    pub class: String,
    /// Catalogue name (`planter`, `tree-3`, ...).
    pub name: String,
    /// Reference point (base centre for landmarks and trees, centre for fruit), world frame.
    pub position: Point3,
    /// Radius of the object's footprint on the ground plane, metres.
    pub footprint_radius_m: f64,
    /// Height of the object's top above the ground, metres.
    pub top_m: f64,
}
