//! drif's oracle, the carrot planner: steer towards a point a fixed distance ahead on the
//! ground-truth path, slow in turns and near the end, stop when close to the end.

use serde::{Deserialize, Serialize};

use aviary_proto::VelocityCommand;

use crate::math::{DVec2, wrap_angle};
use crate::path;

/// Carrot-planner parameters at cage scale (REFERENCE.md A, drif 2019 values); distances
/// are multiplied by the arena's landmark scale.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CarrotParams {
    /// Cruise speed before the arena's limit is applied, m/s.
    pub v_max: f64,
    /// Distance of the carrot ahead of the drone's projection on the path, metres.
    pub lookahead: f64,
    /// The drone slows linearly within this distance of the end, metres.
    pub end_dst: f64,
    /// The planner stops within this distance of the end, metres.
    pub stop_dst: f64,
    /// Heading error to yaw rate, 1/s.
    pub k_yaw: f64,
    /// Actions over which the speed ramps up from rest.
    pub ramp_steps: u32,
    /// With a heading error above this the planner turns in place instead of flying a loop,
    /// radians: a path that doubles back at a segment's end (a "towards" segment ends just
    /// before its landmark) is otherwise cut through the landmark. `pi` or more: never.
    pub turn_in_place_rad: f64,
}

impl Default for CarrotParams {
    fn default() -> Self {
        Self {
            v_max: 1.0,
            lookahead: 0.7,
            end_dst: 0.7,
            stop_dst: 0.25,
            k_yaw: 1.2,
            ramp_steps: 3,
            turn_in_place_rad: std::f64::consts::FRAC_PI_2,
        }
    }
}

impl CarrotParams {
    /// The parameters with every distance multiplied by `k` (speed too, so timing is kept).
    pub fn scaled(&self, k: f64) -> Self {
        Self {
            v_max: self.v_max * k,
            lookahead: self.lookahead * k,
            end_dst: self.end_dst * k,
            stop_dst: self.stop_dst * k,
            ..self.clone()
        }
    }
}

/// The planner's state while following one path.
#[derive(Debug, Clone)]
pub struct CarrotPlanner {
    params: CarrotParams,
    path: Vec<DVec2>,
    cum: Vec<f64>,
    progress: f64,
    steps: u32,
}

impl CarrotPlanner {
    /// A planner for `path` (ground plane, metres).
    pub fn new(params: CarrotParams, path: Vec<DVec2>) -> Self {
        let cum = path::cumulative(&path);
        Self {
            params,
            path,
            cum,
            progress: 0.0,
            steps: 0,
        }
    }

    /// Arc length of the drone's projection on the path, metres.
    pub fn progress(&self) -> f64 {
        self.progress
    }

    /// The next action for a drone at `position` heading `yaw`, limited to forward speed
    /// `v_limit` (m/s) and yaw rate `w_limit` (rad/s).
    pub fn act(
        &mut self,
        position: DVec2,
        yaw: f64,
        v_limit: f64,
        w_limit: f64,
    ) -> VelocityCommand {
        let p = &self.params;
        let total = self.cum.last().copied().unwrap_or(0.0);
        // Search a window ahead of the last progress so loops in the path are not skipped.
        let lo = self
            .cum
            .partition_point(|c| *c < self.progress - p.lookahead)
            .saturating_sub(1);
        let hi = self
            .cum
            .partition_point(|c| *c <= self.progress + 3.0 * p.lookahead)
            + 1;
        let (s, _) = path::project(&self.path, &self.cum, position, lo, hi);
        self.progress = self.progress.max(s);
        let end = self.path.last().copied().unwrap_or(position);
        let d_end = (end - position).length();
        let remaining = total - self.progress;
        self.steps += 1;
        if d_end < p.stop_dst && remaining < 2.0 * p.lookahead {
            return VelocityCommand {
                v_forward: 0.0,
                yaw_rate: 0.0,
                stop: true,
            };
        }
        let carrot = path::point_at(&self.path, &self.cum, self.progress + p.lookahead);
        let to = if remaining < p.lookahead {
            end - position
        } else {
            carrot - position
        };
        let dyaw = wrap_angle(to.y.atan2(to.x) - yaw);
        let mut v = if dyaw.abs() > p.turn_in_place_rad {
            0.0
        } else {
            p.v_max / (1.0 + 2.0 * dyaw.abs() / std::f64::consts::PI)
        };
        v *= (self.steps as f64 / p.ramp_steps.max(1) as f64).min(1.0);
        if d_end < p.end_dst {
            v *= d_end / p.end_dst;
        }
        VelocityCommand {
            v_forward: v.clamp(0.0, v_limit),
            yaw_rate: (p.k_yaw * dyaw).clamp(-w_limit, w_limit),
            stop: false,
        }
    }
}
