//! Navigation instructions with ground-truth paths over arena layouts: a generator of varied
//! English instructions, and loading of instruction sets from JSON (e.g. crowdsourced data).

mod dataset;
mod generator;
mod phrasing;

pub use dataset::{InstructionRecord, InstructionSet, SegmentRecord};
pub use generator::{GeneratorParams, generate_instruction, generate_segment};

use serde::{Deserialize, Serialize};

use crate::math::DVec2;

/// What a segment asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SegmentKind {
    /// Fly to a landmark and stop before it (with a turn when it is not ahead).
    Towards,
    /// Fly past a landmark keeping it on the left.
    PassLeft,
    /// Fly past a landmark keeping it on the right.
    PassRight,
    /// Fly through the gap between two landmarks.
    Between,
    /// Fly around a landmark to its far side, keeping it on the left (counter-clockwise).
    AroundLeft,
    /// Fly around a landmark to its far side, keeping it on the right (clockwise).
    AroundRight,
}

/// One instruction segment and the path that carries it out.
#[derive(Debug, Clone, PartialEq)]
pub struct Segment {
    /// What it asks for.
    pub kind: SegmentKind,
    /// The sentence (lower case, no final period).
    pub text: String,
    /// Object ids of the landmarks it refers to.
    pub landmarks: Vec<u32>,
    /// The ground-truth path, densely sampled, metres; starts where the previous segment ended.
    pub path: Vec<DVec2>,
}

/// A paragraph of segments and its ground-truth path.
#[derive(Debug, Clone, PartialEq)]
pub struct Instruction {
    /// The paragraph as a user would read it.
    pub text: String,
    /// Its segments, in order.
    pub segments: Vec<Segment>,
    /// The whole ground-truth path (segments joined), metres.
    pub path: Vec<DVec2>,
    /// Heading of the drone at the start, radians.
    pub start_yaw: f64,
}

impl Instruction {
    /// An instruction typed for a live flight: no ground-truth path, only where the drone
    /// starts and which way it faces. Its episode is never judged against a path: it does
    /// not end by leaving one, and a stop is not a success.
    pub fn free(text: &str, start: DVec2, start_yaw: f64) -> Self {
        Self {
            text: text.to_string(),
            segments: Vec::new(),
            path: vec![start],
            start_yaw,
        }
    }

    /// Whether it has a ground-truth path to be judged against (not [`Instruction::free`]).
    pub fn has_ground_truth(&self) -> bool {
        self.path.len() >= 2
    }

    /// Where the path starts.
    pub fn start(&self) -> DVec2 {
        self.path.first().copied().unwrap_or(DVec2::ZERO)
    }

    /// Where the path ends: the goal.
    pub fn goal(&self) -> DVec2 {
        self.path.last().copied().unwrap_or(DVec2::ZERO)
    }

    /// Whether the goal lies within the camera's horizontal field of view from the start
    /// (drif's split of every metric).
    pub fn goal_visible_from_start(&self) -> bool {
        let d = self.goal() - self.start();
        let bearing = crate::math::wrap_angle(d.y.atan2(d.x) - self.start_yaw);
        bearing.abs() < crate::world::occlusion::HALF_FOV_RAD
    }
}
