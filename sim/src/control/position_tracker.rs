//! PD tracking of a reference trajectory (the thesis's tracker for pose increments).

use serde::{Deserialize, Serialize};

use crate::math::DVec3;
use crate::quadrotor::Quadrotor;

use super::attitude::AccelerationCommand;
use super::reference::ReferenceSample;

/// PD gains: position error (1/s^2) and velocity error (1/s), horizontal and vertical.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackerGains {
    /// Horizontal position gain, 1/s^2.
    pub kp_xy: f64,
    /// Horizontal velocity gain, 1/s.
    pub kd_xy: f64,
    /// Vertical position gain, 1/s^2.
    pub kp_z: f64,
    /// Vertical velocity gain, 1/s.
    pub kd_z: f64,
    /// Largest commanded horizontal acceleration, m/s^2.
    pub max_accel_xy: f64,
    /// Largest commanded vertical acceleration magnitude, m/s^2.
    pub max_accel_z: f64,
}

impl Default for TrackerGains {
    fn default() -> Self {
        Self {
            kp_xy: 7.0,
            kd_xy: 4.6,
            kp_z: 10.0,
            kd_z: 5.5,
            max_accel_xy: 5.0,
            max_accel_z: 4.0,
        }
    }
}

/// Follows a [`ReferenceSample`] with feed-forward acceleration plus PD feedback.
#[derive(Debug, Clone, Default)]
pub struct PositionTracker {
    /// The gains.
    pub gains: TrackerGains,
}

impl PositionTracker {
    /// A tracker with gains `gains`.
    pub fn new(gains: TrackerGains) -> Self {
        Self { gains }
    }

    /// The acceleration command that pulls the vehicle onto `r`.
    pub fn command(&self, quad: &Quadrotor, r: &ReferenceSample) -> AccelerationCommand {
        let s = quad.state();
        let g = &self.gains;
        let ep = r.position - s.position;
        let ev = r.velocity - s.velocity;
        let mut a = r.acceleration
            + DVec3::new(
                g.kp_xy * ep.x + g.kd_xy * ev.x,
                g.kp_xy * ep.y + g.kd_xy * ev.y,
                g.kp_z * ep.z + g.kd_z * ev.z,
            );
        let h = (a.x * a.x + a.y * a.y).sqrt();
        if h > g.max_accel_xy {
            a.x *= g.max_accel_xy / h;
            a.y *= g.max_accel_xy / h;
        }
        a.z = a.z.clamp(-g.max_accel_z, g.max_accel_z);
        AccelerationCommand {
            accel: a,
            yaw: r.yaw,
            yaw_rate: r.yaw_rate,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::{AttitudeGains, FlightController, Reference, ReferenceSample};
    use crate::quadrotor::QuadrotorParams;

    #[test]
    fn tracks_a_min_jerk_move_to_within_a_centimetre() {
        let p = QuadrotorParams::default();
        let fc = FlightController::new(&p, &AttitudeGains::default());
        let start = DVec3::new(0.0, 0.0, 1.5);
        let mut q = Quadrotor::hovering(p, start, 0.0);
        let target = DVec3::new(1.0, -0.5, 1.8);
        let r = Reference::min_jerk(
            0.0,
            ReferenceSample {
                position: start,
                ..Default::default()
            },
            target,
            0.6,
            2.0,
        );
        let tracker = PositionTracker::default();
        let mut max_err: f64 = 0.0;
        for i in 0..1500 {
            let t = i as f64 * 0.002;
            let s = r.sample(t);
            let a = tracker.command(&q, &s);
            q.step(&fc.rotor_commands(&q, &a), 0.002);
            max_err = max_err.max((q.state().position - r.sample(t + 0.002).position).length());
        }
        assert!(max_err < 0.05, "tracking error peaked at {max_err}");
        assert!((q.state().position - target).length() < 0.01);
        assert!((crate::math::heading_of(q.state().attitude) - 0.6).abs() < 0.01);
    }
}
