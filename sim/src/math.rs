//! Vector types (glam's f64 types, as re-exported by rapier) and attitude conversions.
//!
//! Frames and angle conventions are those of `aviary_proto` (world ENU, body FLU,
//! yaw-pitch-roll Z-Y'-X'').

pub use rapier3d_f64::glamx::{DMat3, DMat4, DQuat, DVec2, DVec3, EulerRot};

use aviary_proto::Pose;

/// Quaternion (body to world) from yaw, pitch, roll in radians.
pub fn quat_from_ypr(yaw: f64, pitch: f64, roll: f64) -> DQuat {
    DQuat::from_euler(EulerRot::ZYX, yaw, pitch, roll)
}

/// Yaw, pitch, roll in radians from a body-to-world quaternion.
pub fn ypr_from_quat(q: DQuat) -> (f64, f64, f64) {
    q.to_euler(EulerRot::ZYX)
}

/// The proto pose of a position and attitude.
pub fn pose_of(position: DVec3, attitude: DQuat) -> Pose {
    let (yaw, pitch, roll) = ypr_from_quat(attitude);
    Pose {
        position: position.to_array(),
        yaw,
        pitch,
        roll,
    }
}

/// Rotation by `angle` radians about world z applied to a ground-plane vector.
pub fn rotate2(v: DVec2, angle: f64) -> DVec2 {
    let (s, c) = angle.sin_cos();
    DVec2::new(c * v.x - s * v.y, s * v.x + c * v.y)
}

/// Heading (yaw of the body x axis projected on the ground plane), radians.
pub fn heading_of(attitude: DQuat) -> f64 {
    let fwd = attitude * DVec3::X;
    fwd.y.atan2(fwd.x)
}

pub use aviary_proto::pose::wrap_angle;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ypr_round_trip_and_conventions() {
        let q = quat_from_ypr(0.3, -0.2, 0.1);
        let (y, p, r) = ypr_from_quat(q);
        assert!((y - 0.3).abs() < 1e-12 && (p + 0.2).abs() < 1e-12 && (r - 0.1).abs() < 1e-12);
        // Positive yaw turns the nose from east towards north.
        let fwd = quat_from_ypr(std::f64::consts::FRAC_PI_2, 0.0, 0.0) * DVec3::X;
        assert!((fwd - DVec3::Y).length() < 1e-12);
        // Positive pitch lowers the nose.
        let fwd = quat_from_ypr(0.0, 0.3, 0.0) * DVec3::X;
        assert!(fwd.z < 0.0);
        // Positive roll lowers the right side (body -y).
        let right = quat_from_ypr(0.0, 0.0, 0.3) * DVec3::NEG_Y;
        assert!(right.z < 0.0);
    }
}
