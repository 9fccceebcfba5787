//! The thesis's action labels: pose increments at future times, read off a reference
//! trajectory and expressed in the heading frame of the pose they start from.

use aviary_proto::{Pose, PoseIncrement};

use crate::control::{Reference, ReferenceSample};
use crate::math::{DVec2, DVec3, rotate2, wrap_angle};

/// Pitch and roll (radians) a quadrotor flies to produce acceleration `a` (world, m/s^2) at
/// heading `yaw` (differential flatness).
pub fn attitude_for_acceleration(a: DVec3, yaw: f64, gravity: f64) -> (f64, f64) {
    let f = a + DVec3::new(0.0, 0.0, gravity);
    let h = rotate2(DVec2::new(f.x, f.y), -yaw);
    // Positive pitch (nose down) accelerates forward; positive roll (right side down)
    // accelerates to the right (negative heading-frame y).
    let pitch = h.x.atan2(f.z);
    let roll = (-h.y).atan2((f.z * f.z + h.x * h.x).sqrt());
    (pitch, roll)
}

/// The increment from `from` to the reference state `r`.
pub fn increment_to(from: &Pose, r: &ReferenceSample, gravity: f64) -> PoseIncrement {
    let d = r.position - DVec3::from_array(from.position);
    let h = rotate2(DVec2::new(d.x, d.y), -from.yaw);
    let (pitch, roll) = attitude_for_acceleration(r.acceleration, r.yaw, gravity);
    PoseIncrement {
        dx: h.x,
        dy: h.y,
        dz: d.z,
        dyaw: wrap_angle(r.yaw - from.yaw),
        dpitch: pitch - from.pitch,
        droll: roll - from.roll,
    }
}

/// Increments from `from` (at time `t`) to the reference at `t + period`, `t + 2 period`, ...
pub fn waypoints_from_reference(
    reference: &Reference,
    t: f64,
    from: &Pose,
    count: usize,
    period: f64,
    gravity: f64,
) -> Vec<PoseIncrement> {
    (1..=count)
        .map(|k| increment_to(from, &reference.sample(t + period * k as f64), gravity))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flatness_signs_match_the_attitude_convention() {
        let g = 9.81;
        let (p, r) = attitude_for_acceleration(DVec3::new(2.0, 0.0, 0.0), 0.0, g);
        assert!(p > 0.0 && r.abs() < 1e-12);
        // Accelerating north while facing north is forward too.
        let (p, r) =
            attitude_for_acceleration(DVec3::new(0.0, 2.0, 0.0), std::f64::consts::FRAC_PI_2, g);
        assert!(p > 0.0 && r.abs() < 1e-9);
        // Accelerating to the left (north while facing east) needs negative roll.
        let (_, r) = attitude_for_acceleration(DVec3::new(0.0, 2.0, 0.0), 0.0, g);
        assert!(r < 0.0);
    }

    #[test]
    fn increments_are_in_the_heading_frame() {
        let from = Pose::level([1.0, 1.0, 1.0], std::f64::consts::FRAC_PI_2);
        let r = ReferenceSample {
            position: DVec3::new(1.0, 2.0, 1.5),
            yaw: std::f64::consts::FRAC_PI_2 + 0.1,
            ..Default::default()
        };
        let inc = increment_to(&from, &r, 9.81);
        assert!(
            (inc.dx - 1.0).abs() < 1e-12 && inc.dy.abs() < 1e-12 && (inc.dz - 0.5).abs() < 1e-12
        );
        assert!((inc.dyaw - 0.1).abs() < 1e-12);
    }
}
