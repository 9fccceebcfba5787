//! Control allocation: total thrust and body torques to rotor speeds.

use crate::math::DVec3;
use crate::quadrotor::QuadrotorParams;

/// Inverts the X-configuration allocation `[T, tau] = M [w_i^2]`.
#[derive(Debug, Clone)]
pub struct Mixer {
    inv_4kf: f64,
    inv_4kfd: f64,
    inv_4km: f64,
    w2_min: f64,
    w2_max: f64,
}

impl Mixer {
    /// A mixer for the given vehicle.
    pub fn new(p: &QuadrotorParams) -> Self {
        let d = p.arm_length_m / std::f64::consts::SQRT_2;
        Self {
            inv_4kf: 1.0 / (4.0 * p.thrust_coefficient),
            inv_4kfd: 1.0 / (4.0 * p.thrust_coefficient * d),
            inv_4km: 1.0 / (4.0 * p.torque_coefficient),
            w2_min: p.rotor_speed_min * p.rotor_speed_min,
            w2_max: p.rotor_speed_max * p.rotor_speed_max,
        }
    }

    /// Rotor speed commands (rad/s; FL, FR, RR, RL) for thrust `thrust` (N) and body torque
    /// `torque` (N m). When the rotors saturate, yaw torque is given up first, then the result
    /// is clamped to the motor range.
    pub fn rotor_speeds(&self, thrust: f64, torque: DVec3) -> [f64; 4] {
        let t = thrust * self.inv_4kf;
        let x = torque.x * self.inv_4kfd;
        let y = torque.y * self.inv_4kfd;
        let z = torque.z * self.inv_4km;
        let base = [t + x - y, t - x - y, t - x + y, t + x + y];
        let yaw = [-z, z, -z, z];
        // Largest fraction of the yaw torque every rotor can still deliver.
        let mut scale: f64 = 1.0;
        for i in 0..4 {
            let w2 = base[i] + yaw[i];
            if w2 > self.w2_max && yaw[i] > 0.0 {
                scale = scale.min(((self.w2_max - base[i]) / yaw[i]).max(0.0));
            } else if w2 < self.w2_min && yaw[i] < 0.0 {
                scale = scale.min(((self.w2_min - base[i]) / yaw[i]).max(0.0));
            }
        }
        let mut out = [0.0; 4];
        for i in 0..4 {
            out[i] = (base[i] + scale * yaw[i])
                .clamp(self.w2_min, self.w2_max)
                .sqrt();
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::quadrotor::Quadrotor;

    #[test]
    fn mixer_inverts_the_rotor_wrench() {
        let p = QuadrotorParams::default();
        let m = Mixer::new(&p);
        let q = Quadrotor::hovering(p.clone(), DVec3::ZERO, 0.0);
        let tau = DVec3::new(0.2, -0.15, 0.03);
        let w = m.rotor_speeds(p.weight_n() * 1.1, tau);
        let (thrust, torque) = q.rotor_wrench(&w);
        assert!((thrust - p.weight_n() * 1.1).abs() < 1e-9);
        assert!((torque - tau).length() < 1e-9, "{torque:?}");
    }

    #[test]
    fn saturation_sacrifices_yaw_first() {
        let p = QuadrotorParams::default();
        let m = Mixer::new(&p);
        let q = Quadrotor::hovering(p.clone(), DVec3::ZERO, 0.0);
        let tau = DVec3::new(0.0, 0.3, 2.0);
        let w = m.rotor_speeds(p.weight_n(), tau);
        let (thrust, torque) = q.rotor_wrench(&w);
        assert!((thrust - p.weight_n()).abs() / p.weight_n() < 1e-6);
        assert!((torque.y - 0.3).abs() < 1e-6);
        assert!(torque.z > 0.0 && torque.z < 2.0);
    }
}
