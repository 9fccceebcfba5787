//! Poses and points (world ENU frame, metres and radians; see the crate docs).

use serde::{Deserialize, Serialize};

/// A point in the world frame, `[x, y, z]` in metres.
pub type Point3 = [f64; 3];

/// A point on the ground plane, `[x, y]` in metres (world frame).
pub type Point2 = [f64; 2];

/// A 6-DoF pose: world position plus yaw-pitch-roll attitude (radians, Z-Y'-X'').
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default, utoipa::ToSchema)]
pub struct Pose {
    /// Position of the body origin (the centre of mass) in the world frame, metres.
    #[schema(value_type = Vec<f64>, min_items = 3, max_items = 3)]
    pub position: Point3,
    /// Heading: rotation about world `z`, radians, 0 = facing east, positive = left turn.
    pub yaw: f64,
    /// Rotation about the body `y` axis, radians, positive = nose down.
    pub pitch: f64,
    /// Rotation about the body `x` axis, radians, positive = right side down.
    pub roll: f64,
}

impl Pose {
    /// A level pose at `position` facing `yaw`.
    pub fn level(position: Point3, yaw: f64) -> Self {
        Self {
            position,
            yaw,
            pitch: 0.0,
            roll: 0.0,
        }
    }

    /// The ground-plane projection of the position.
    pub fn xy(&self) -> Point2 {
        [self.position[0], self.position[1]]
    }
}

/// Wraps an angle to `(-pi, pi]` radians.
pub fn wrap_angle(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut r = a % two_pi;
    if r <= -std::f64::consts::PI {
        r += two_pi;
    } else if r > std::f64::consts::PI {
        r -= two_pi;
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn wrap_angle_stays_in_half_open_interval() {
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(0.5) - 0.5).abs() < 1e-15);
        assert!((wrap_angle(-0.5 - 4.0 * PI) + 0.5).abs() < 1e-12);
    }
}
