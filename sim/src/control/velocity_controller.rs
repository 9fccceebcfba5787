//! drif's action space: forward speed and yaw rate at a fixed flight height.

use serde::{Deserialize, Serialize};

use aviary_proto::VelocityCommand;

use crate::math::{DVec3, heading_of, wrap_angle};
use crate::quadrotor::Quadrotor;

use super::attitude::AccelerationCommand;

/// Gains of the velocity loop (1/s) and the altitude hold (1/s^2, 1/s).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VelocityGains {
    /// Horizontal velocity error to acceleration, 1/s.
    pub velocity: f64,
    /// Altitude error to vertical acceleration, 1/s^2.
    pub altitude: f64,
    /// Vertical velocity error to vertical acceleration, 1/s.
    pub climb_rate: f64,
    /// Time constant of the first-order filter on the commanded yaw rate, seconds. The heading
    /// reference integrates the filtered rate, so the yaw loop never has to catch up with a
    /// rate step it could not follow (which would overshoot the rate).
    pub yaw_rate_time_constant_s: f64,
}

impl Default for VelocityGains {
    fn default() -> Self {
        Self {
            velocity: 3.2,
            altitude: 9.0,
            climb_rate: 5.0,
            yaw_rate_time_constant_s: 0.15,
        }
    }
}

/// Tracks `(v_forward, yaw_rate)` while holding `height`. The heading reference integrates the
/// commanded yaw rate, so heading does not drift when the vehicle lags the command.
#[derive(Debug, Clone)]
pub struct VelocityController {
    gains: VelocityGains,
    height: f64,
    yaw_ref: f64,
    yaw_rate_ref: f64,
}

impl VelocityController {
    /// A controller holding `height` metres, heading reference taken from the vehicle.
    pub fn new(gains: VelocityGains, height: f64, quad: &Quadrotor) -> Self {
        Self {
            gains,
            height,
            yaw_ref: heading_of(quad.state().attitude),
            yaw_rate_ref: 0.0,
        }
    }

    /// The height held, metres.
    pub fn height(&self) -> f64 {
        self.height
    }

    /// The heading reference, radians.
    pub fn yaw_reference(&self) -> f64 {
        self.yaw_ref
    }

    /// One control step of `dt` seconds towards `cmd` (stop is treated as zero speed).
    pub fn command(
        &mut self,
        quad: &Quadrotor,
        cmd: &VelocityCommand,
        dt: f64,
    ) -> AccelerationCommand {
        let s = quad.state();
        let (v, w) = if cmd.stop {
            (0.0, 0.0)
        } else {
            (cmd.v_forward, cmd.yaw_rate)
        };
        let g = &self.gains;
        let k = 1.0 - (-dt / g.yaw_rate_time_constant_s.max(1e-6)).exp();
        self.yaw_rate_ref += (w - self.yaw_rate_ref) * k;
        let w = self.yaw_rate_ref;
        self.yaw_ref = wrap_angle(self.yaw_ref + w * dt);
        let (sy, cy) = self.yaw_ref.sin_cos();
        let v_des = DVec3::new(v * cy, v * sy, 0.0);
        // Centripetal feed-forward keeps a turning drone on its arc.
        let a_turn = DVec3::new(-sy, cy, 0.0) * (v * w);
        let mut a = g.velocity * (v_des - DVec3::new(s.velocity.x, s.velocity.y, 0.0)) + a_turn;
        a.z = g.altitude * (self.height - s.position.z) - g.climb_rate * s.velocity.z;
        AccelerationCommand {
            accel: a,
            yaw: self.yaw_ref,
            yaw_rate: w,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::{AttitudeGains, FlightController};
    use crate::quadrotor::QuadrotorParams;

    /// Flies a step command from hover and returns forward speed samples every 2 ms.
    fn step_response(cmd: VelocityCommand, seconds: f64) -> (Vec<f64>, Quadrotor) {
        let p = QuadrotorParams::default();
        let fc = FlightController::new(&p, &AttitudeGains::default());
        let mut q = Quadrotor::hovering(p, DVec3::new(1.0, 1.0, 0.7), 0.3);
        let mut vc = VelocityController::new(VelocityGains::default(), 0.7, &q);
        let mut speeds = Vec::new();
        for _ in 0..(seconds / 0.002) as usize {
            let a = vc.command(&q, &cmd, 0.002);
            let w = fc.rotor_commands(&q, &a);
            q.step(&w, 0.002);
            let h = heading_of(q.state().attitude);
            speeds.push(q.state().velocity.x * h.cos() + q.state().velocity.y * h.sin());
        }
        (speeds, q)
    }

    #[test]
    fn forward_speed_step_reaches_90_percent_within_1s_without_much_overshoot() {
        let cmd = VelocityCommand {
            v_forward: 0.7,
            yaw_rate: 0.0,
            stop: false,
        };
        let (speeds, q) = step_response(cmd, 4.0);
        let t90 = speeds
            .iter()
            .position(|v| *v >= 0.9 * 0.7)
            .map(|i| (i + 1) as f64 * 0.002);
        let peak = speeds.iter().cloned().fold(f64::MIN, f64::max);
        assert!(t90.is_some_and(|t| t <= 1.0), "90% rise time {t90:?}");
        assert!(peak < 0.7 * 1.2, "overshoot: peak {peak}");
        let last = speeds[speeds.len() - 1];
        assert!((last - 0.7).abs() < 0.02, "steady state {last}");
        assert!(
            (q.state().position.z - 0.7).abs() < 0.02,
            "height {}",
            q.state().position.z
        );
    }

    #[test]
    fn yaw_rate_step_is_tracked_and_height_held() {
        let cmd = VelocityCommand {
            v_forward: 0.5,
            yaw_rate: 1.0,
            stop: false,
        };
        let p = QuadrotorParams::default();
        let fc = FlightController::new(&p, &AttitudeGains::default());
        let mut q = Quadrotor::hovering(p, DVec3::new(0.0, 0.0, 0.7), 0.0);
        let mut vc = VelocityController::new(VelocityGains::default(), 0.7, &q);
        let mut rates = Vec::new();
        for _ in 0..1500 {
            let a = vc.command(&q, &cmd, 0.002);
            let w = fc.rotor_commands(&q, &a);
            q.step(&w, 0.002);
            rates.push((q.state().attitude * q.state().angular_velocity).z);
        }
        let t90 = rates
            .iter()
            .position(|r| *r >= 0.9)
            .map(|i| (i + 1) as f64 * 0.002);
        assert!(t90.is_some_and(|t| t <= 1.0), "yaw rate 90% rise {t90:?}");
        let peak = rates.iter().cloned().fold(f64::MIN, f64::max);
        assert!(peak < 1.2, "yaw rate overshoot {peak}");
        assert!((q.state().position.z - 0.7).abs() < 0.03);
        let err = wrap_angle(vc.yaw_reference() - heading_of(q.state().attitude));
        assert!(err.abs() < 0.05, "heading lag {err}");
    }

    #[test]
    fn stop_brings_the_drone_to_rest() {
        let p = QuadrotorParams::default();
        let fc = FlightController::new(&p, &AttitudeGains::default());
        let mut q = Quadrotor::hovering(p, DVec3::new(0.0, 0.0, 0.7), 0.0);
        let mut vc = VelocityController::new(VelocityGains::default(), 0.7, &q);
        let go = VelocityCommand {
            v_forward: 0.7,
            yaw_rate: 0.0,
            stop: false,
        };
        let stop = VelocityCommand { stop: true, ..go };
        for i in 0..2000 {
            let c = if i < 1000 { &go } else { &stop };
            let a = vc.command(&q, c, 0.002);
            let w = fc.rotor_commands(&q, &a);
            q.step(&w, 0.002);
        }
        assert!(q.state().velocity.length() < 0.02);
    }
}
