//! Actions a policy can send to a drone.

use serde::{Deserialize, Serialize};

/// drif's action: a velocity configuration held until the next action (heading frame).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct VelocityCommand {
    /// Forward speed along the heading, m/s (drif limits it to 0.7 m/s in the arena).
    pub v_forward: f64,
    /// Yaw rate, rad/s, positive = turn left (drif limits it to 1.0 rad/s in the arena).
    pub yaw_rate: f64,
    /// Ends the episode: the drone declares it has arrived.
    pub stop: bool,
}

/// The thesis's action: a 6-DoF pose increment relative to the drone's current pose.
///
/// Translation is expressed in the heading frame at the moment the increment is issued
/// (`dx` forward, `dy` left, `dz` up, metres); the angles are added to the current attitude
/// (radians). A quadrotor cannot hold pitch and roll independently of its acceleration, so the
/// trackers follow `dx, dy, dz, dyaw` and report pitch and roll as flown.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct PoseIncrement {
    /// Forward displacement, metres (heading frame).
    pub dx: f64,
    /// Leftward displacement, metres (heading frame).
    pub dy: f64,
    /// Upward displacement, metres.
    pub dz: f64,
    /// Yaw change, radians, positive = left.
    pub dyaw: f64,
    /// Pitch change, radians.
    pub dpitch: f64,
    /// Roll change, radians.
    pub droll: f64,
}

impl PoseIncrement {
    /// The six components in the thesis's order `(x, y, z, yaw, pitch, roll)`.
    pub fn to_array(&self) -> [f64; 6] {
        [
            self.dx,
            self.dy,
            self.dz,
            self.dyaw,
            self.dpitch,
            self.droll,
        ]
    }

    /// Builds an increment from `(x, y, z, yaw, pitch, roll)`.
    pub fn from_array(a: [f64; 6]) -> Self {
        Self {
            dx: a[0],
            dy: a[1],
            dz: a[2],
            dyaw: a[3],
            dpitch: a[4],
            droll: a[5],
        }
    }
}

/// One action of a policy, tagged by `"kind"` in JSON.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Action {
    /// Hold a forward speed and yaw rate at the task's flight height (drif).
    Velocity(VelocityCommand),
    /// Fly to a pose increment, reached at the end of the action period with the increment's
    /// mean velocity (a stream of increments flies smoothly).
    PoseIncrement(PoseIncrement),
    /// Fly through pose increments at `+period, +2 period, ...` seconds (the thesis's three
    /// predicted waypoints, all relative to the pose at which the action is issued).
    Waypoints {
        /// Increments relative to the current pose, one per `period_s`.
        increments: Vec<PoseIncrement>,
        /// Time between successive waypoints, seconds.
        period_s: f64,
    },
    /// Hold the current position and heading.
    Hover,
}
