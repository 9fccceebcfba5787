//! Acceleration commands to thrust and attitude, and geometric attitude control on SO(3)
//! (after Lee, Leok and McClamroch, 2010).

use serde::{Deserialize, Serialize};

use crate::math::{DMat3, DVec3};
use crate::quadrotor::{Quadrotor, QuadrotorParams};

use super::mixer::Mixer;

/// What the outer loops ask of the inner loop.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AccelerationCommand {
    /// Desired acceleration of the centre of mass, world frame, m/s^2 (gravity excluded: zero
    /// means hover).
    pub accel: DVec3,
    /// Desired heading, radians.
    pub yaw: f64,
    /// Heading rate feed-forward, rad/s.
    pub yaw_rate: f64,
}

/// Gains of the attitude loop, expressed as natural frequency (rad/s) and damping ratio so
/// that they scale with the vehicle's inertia.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AttitudeGains {
    /// Roll/pitch loop natural frequency, rad/s.
    pub tilt_frequency: f64,
    /// Yaw loop natural frequency, rad/s.
    pub yaw_frequency: f64,
    /// Damping ratio of both loops.
    pub damping: f64,
    /// Largest tilt the controller commands, radians.
    pub max_tilt_rad: f64,
}

impl Default for AttitudeGains {
    fn default() -> Self {
        Self {
            tilt_frequency: 16.0,
            yaw_frequency: 6.0,
            damping: 0.9,
            max_tilt_rad: 0.6,
        }
    }
}

/// The inner loop: acceleration command to rotor speed commands.
#[derive(Debug, Clone)]
pub struct FlightController {
    mixer: Mixer,
    k_r: DVec3,
    k_w: DVec3,
    inertia: DVec3,
    mass: f64,
    gravity: f64,
    max_tilt_tan: f64,
}

impl FlightController {
    /// A controller for vehicle `p` with attitude gains `g`.
    pub fn new(p: &QuadrotorParams, g: &AttitudeGains) -> Self {
        let i = p.inertia();
        let wn = DVec3::new(g.tilt_frequency, g.tilt_frequency, g.yaw_frequency);
        Self {
            mixer: Mixer::new(p),
            k_r: i * wn * wn,
            k_w: 2.0 * g.damping * i * wn,
            inertia: i,
            mass: p.mass_kg,
            gravity: p.gravity,
            max_tilt_tan: g.max_tilt_rad.tan(),
        }
    }

    /// Total thrust (N) and desired attitude for an acceleration command, compensating drag.
    pub fn thrust_and_attitude(&self, quad: &Quadrotor, cmd: &AccelerationCommand) -> (f64, DMat3) {
        let s = quad.state();
        // Force the rotors must produce: m (a + g) minus the drag acting now.
        let mut f =
            self.mass * (cmd.accel + DVec3::new(0.0, 0.0, self.gravity)) - quad.drag(s.velocity);
        f.z = f.z.max(0.2 * self.mass * self.gravity);
        let horizontal = DVec3::new(f.x, f.y, 0.0).length();
        let limit = f.z * self.max_tilt_tan;
        if horizontal > limit {
            let k = limit / horizontal;
            f.x *= k;
            f.y *= k;
        }
        let b3 = f.normalize();
        let (sy, cy) = cmd.yaw.sin_cos();
        let b1c = DVec3::new(cy, sy, 0.0);
        let b2 = b3.cross(b1c).normalize();
        let b1 = b2.cross(b3);
        let r_des = DMat3::from_cols(b1, b2, b3);
        let body_z = s.attitude * DVec3::Z;
        (f.dot(body_z).max(0.0), r_des)
    }

    /// Body torque (N m) that drives the attitude to `r_des` with body yaw rate `yaw_rate`.
    pub fn attitude_torque(&self, quad: &Quadrotor, r_des: &DMat3, yaw_rate: f64) -> DVec3 {
        let s = quad.state();
        let r = DMat3::from_quat(s.attitude);
        let e = 0.5 * (r_des.transpose() * r - r.transpose() * *r_des);
        let e_r = DVec3::new(e.y_axis.z, e.z_axis.x, e.x_axis.y);
        let w_des = r.transpose() * (*r_des * DVec3::new(0.0, 0.0, yaw_rate));
        let e_w = s.angular_velocity - w_des;
        let w = s.angular_velocity;
        -self.k_r * e_r - self.k_w * e_w + w.cross(self.inertia * w)
    }

    /// Rotor speed commands (rad/s) for an acceleration command.
    pub fn rotor_commands(&self, quad: &Quadrotor, cmd: &AccelerationCommand) -> [f64; 4] {
        let (thrust, r_des) = self.thrust_and_attitude(quad, cmd);
        let torque = self.attitude_torque(quad, &r_des, cmd.yaw_rate);
        self.mixer.rotor_speeds(thrust, torque)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::heading_of;

    #[test]
    fn hover_command_holds_position_with_weight_thrust() {
        let p = QuadrotorParams::default();
        let fc = FlightController::new(&p, &AttitudeGains::default());
        let mut q = Quadrotor::hovering(p.clone(), DVec3::new(0.0, 0.0, 1.0), 0.5);
        let cmd = AccelerationCommand {
            accel: DVec3::ZERO,
            yaw: 0.5,
            yaw_rate: 0.0,
        };
        let mut thrust_sum = 0.0;
        for _ in 0..1000 {
            let w = fc.rotor_commands(&q, &cmd);
            let f = q.step(&w, 0.002);
            thrust_sum += f.thrust_world.z;
        }
        let mean = thrust_sum / 1000.0;
        assert!(
            (mean - p.weight_n()).abs() / p.weight_n() < 0.01,
            "thrust {mean}"
        );
        assert!((heading_of(q.state().attitude) - 0.5).abs() < 1e-3);
    }

    #[test]
    fn attitude_loop_recovers_from_a_large_tilt() {
        let p = QuadrotorParams::default();
        let fc = FlightController::new(&p, &AttitudeGains::default());
        let mut q = Quadrotor::hovering(p.clone(), DVec3::new(0.0, 0.0, 5.0), 0.0);
        let mut s = *q.state();
        s.attitude = crate::math::quat_from_ypr(0.4, 0.5, -0.4);
        q.set_state(s);
        let cmd = AccelerationCommand {
            accel: DVec3::ZERO,
            yaw: 0.0,
            yaw_rate: 0.0,
        };
        for _ in 0..1500 {
            let w = fc.rotor_commands(&q, &cmd);
            q.step(&w, 0.002);
        }
        let up = q.state().attitude * DVec3::Z;
        assert!(up.z > 0.9999, "still tilted: {up:?}");
        assert!(heading_of(q.state().attitude).abs() < 0.01);
    }
}
