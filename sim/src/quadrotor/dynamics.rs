//! Rigid-body dynamics of the quadrotor, integrated directly.
//!
//! Translation uses the exact solution for a force held constant over the step
//! (`p += v dt + a dt^2 / 2`), so free fall is exact and the work-energy balance closes to
//! rounding. Rotation integrates Euler's equations with RK4 (the gyroscopic term makes them
//! non-linear) and the attitude with the mid-step rate. Motors follow a first-order lag, solved
//! exactly for a command held over the step.

use crate::math::{DQuat, DVec3};

use super::params::{QuadrotorParams, RotorLayout};

/// Full dynamic state of the vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QuadrotorState {
    /// Centre-of-mass position, world ENU, metres.
    pub position: DVec3,
    /// Velocity, world frame, m/s.
    pub velocity: DVec3,
    /// Attitude: rotation from body FLU to world ENU.
    pub attitude: DQuat,
    /// Angular velocity in the body frame, rad/s.
    pub angular_velocity: DVec3,
    /// Actual rotor speeds (after the motor lag), rad/s.
    pub rotor_speeds: [f64; 4],
}

impl QuadrotorState {
    /// At rest at `position` facing `yaw`, rotors stopped.
    pub fn at_rest(position: DVec3, yaw: f64) -> Self {
        Self {
            position,
            velocity: DVec3::ZERO,
            attitude: DQuat::from_rotation_z(yaw),
            angular_velocity: DVec3::ZERO,
            rotor_speeds: [0.0; 4],
        }
    }
}

/// Forces and torques applied during one step (held constant over it).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepForces {
    /// Total rotor thrust in the world frame, newtons.
    pub thrust_world: DVec3,
    /// Aerodynamic drag in the world frame, newtons.
    pub drag_world: DVec3,
    /// Rotor torque about the body axes, N m (drag torque not included).
    pub torque_body: DVec3,
}

/// A quadrotor with its parameters and state.
#[derive(Debug, Clone)]
pub struct Quadrotor {
    params: QuadrotorParams,
    layout: RotorLayout,
    inertia: DVec3,
    inertia_inv: DVec3,
    state: QuadrotorState,
    /// `(dt, 1 - exp(-dt / tau))`, cached because the step size rarely changes.
    motor_alpha: (f64, f64),
}

impl Quadrotor {
    /// A vehicle with the given parameters and initial state.
    pub fn new(params: QuadrotorParams, state: QuadrotorState) -> Self {
        let layout = params.rotor_layout();
        let inertia = params.inertia();
        Self {
            layout,
            inertia,
            inertia_inv: DVec3::ONE / inertia,
            state,
            motor_alpha: (f64::NAN, 0.0),
            params,
        }
    }

    /// A vehicle at rest at `position`, rotors spinning at hover speed.
    pub fn hovering(params: QuadrotorParams, position: DVec3, yaw: f64) -> Self {
        let w = params.hover_rotor_speed();
        let mut state = QuadrotorState::at_rest(position, yaw);
        state.rotor_speeds = [w; 4];
        Self::new(params, state)
    }

    /// The parameters.
    pub fn params(&self) -> &QuadrotorParams {
        &self.params
    }

    /// The current state.
    pub fn state(&self) -> &QuadrotorState {
        &self.state
    }

    /// Replaces the state (teleport).
    pub fn set_state(&mut self, state: QuadrotorState) {
        self.state = state;
    }

    /// Total thrust (N, along body z) and rotor torque (N m, body frame) at rotor speeds `w`.
    pub fn rotor_wrench(&self, w: &[f64; 4]) -> (f64, DVec3) {
        let kf = self.params.thrust_coefficient;
        let km = self.params.torque_coefficient;
        let mut thrust = 0.0;
        let mut torque = DVec3::ZERO;
        for ((wi, r), spin) in w.iter().zip(&self.layout.positions).zip(&self.layout.spins) {
            let w2 = wi * wi;
            let f = kf * w2;
            thrust += f;
            // r x (0, 0, f), plus the reaction to the rotor's aerodynamic drag torque.
            torque += DVec3::new(r.y * f, -r.x * f, -spin * km * w2);
        }
        (thrust, torque)
    }

    /// Aerodynamic drag on the airframe for world velocity `v`, newtons.
    pub fn drag(&self, v: DVec3) -> DVec3 {
        -(self.params.drag_linear + self.params.drag_quadratic * v.length()) * v
    }

    /// Angular acceleration in the body frame for rate `w` under rotor torque `tau`.
    fn angular_acceleration(&self, w: DVec3, tau: DVec3) -> DVec3 {
        let iw = self.inertia * w;
        (tau - self.params.drag_angular * w - w.cross(iw)) * self.inertia_inv
    }

    /// Advances the state by `dt` seconds with the motors commanded to `rotor_commands`
    /// (rad/s, clamped to the motor range). Returns the forces applied during the step.
    pub fn step(&mut self, rotor_commands: &[f64; 4], dt: f64) -> StepForces {
        if self.motor_alpha.0 != dt {
            self.motor_alpha = (dt, 1.0 - (-dt / self.params.motor_time_constant_s).exp());
        }
        let alpha = self.motor_alpha.1;
        let (w_min, w_max) = (self.params.rotor_speed_min, self.params.rotor_speed_max);
        let s = &mut self.state;
        for (w, cmd) in s.rotor_speeds.iter_mut().zip(rotor_commands) {
            let target = if *cmd <= 0.0 {
                0.0
            } else {
                cmd.clamp(w_min, w_max)
            };
            *w += (target - *w) * alpha;
        }
        let rotor_speeds = s.rotor_speeds;
        let (thrust, torque_body) = self.rotor_wrench(&rotor_speeds);

        let s = self.state;
        let thrust_world = s.attitude * DVec3::new(0.0, 0.0, thrust);
        let drag_world = self.drag(s.velocity);
        let gravity = DVec3::new(0.0, 0.0, -self.params.gravity);
        let accel = (thrust_world + drag_world) / self.params.mass_kg + gravity;

        let position = s.position + s.velocity * dt + 0.5 * accel * (dt * dt);
        let velocity = s.velocity + accel * dt;

        // RK4 on Euler's equations with the torque held over the step.
        let w0 = s.angular_velocity;
        let k1 = self.angular_acceleration(w0, torque_body);
        let k2 = self.angular_acceleration(w0 + 0.5 * dt * k1, torque_body);
        let k3 = self.angular_acceleration(w0 + 0.5 * dt * k2, torque_body);
        let k4 = self.angular_acceleration(w0 + dt * k3, torque_body);
        let w1 = w0 + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
        let w_mid = 0.5 * (w0 + w1);
        let attitude = (s.attitude * DQuat::from_scaled_axis(w_mid * dt)).normalize();

        self.state = QuadrotorState {
            position,
            velocity,
            attitude,
            angular_velocity: w1,
            rotor_speeds,
        };
        StepForces {
            thrust_world,
            drag_world,
            torque_body,
        }
    }

    /// Body rotational kinetic energy, joules.
    pub fn rotational_energy(&self) -> f64 {
        let w = self.state.angular_velocity;
        0.5 * (self.inertia * w).dot(w)
    }

    /// Angular momentum in the world frame, kg m^2 / s.
    pub fn angular_momentum_world(&self) -> DVec3 {
        self.state.attitude * (self.inertia * self.state.angular_velocity)
    }

    /// Translational kinetic plus gravitational potential energy, joules.
    pub fn mechanical_energy(&self) -> f64 {
        let s = &self.state;
        0.5 * self.params.mass_kg * s.velocity.length_squared()
            + self.params.mass_kg * self.params.gravity * s.position.z
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn no_drag() -> QuadrotorParams {
        QuadrotorParams {
            drag_linear: 0.0,
            drag_quadratic: 0.0,
            drag_angular: 0.0,
            ..Default::default()
        }
    }

    #[test]
    fn hover_rotor_speed_carries_the_weight() {
        let p = QuadrotorParams::default();
        let q = Quadrotor::hovering(p.clone(), DVec3::new(0.0, 0.0, 1.0), 0.3);
        let (thrust, torque) = q.rotor_wrench(&q.state().rotor_speeds);
        assert!((thrust - p.mass_kg * p.gravity).abs() / (p.mass_kg * p.gravity) < 1e-12);
        assert!(torque.length() < 1e-12);
        let mut q = q;
        let w = [p.hover_rotor_speed(); 4];
        for _ in 0..500 {
            q.step(&w, 0.002);
        }
        // One second of open-loop hover: the vehicle stays put.
        let s = q.state();
        assert!(
            (s.position - DVec3::new(0.0, 0.0, 1.0)).length() < 1e-9,
            "{:?}",
            s.position
        );
        assert!(s.angular_velocity.length() < 1e-12);
    }

    #[test]
    fn free_fall_matches_half_g_t_squared() {
        let p = no_drag();
        let mut q = Quadrotor::new(
            p.clone(),
            QuadrotorState::at_rest(DVec3::new(0.0, 0.0, 10.0), 0.0),
        );
        for _ in 0..500 {
            q.step(&[0.0; 4], 0.002);
        }
        let fallen = 10.0 - q.state().position.z;
        let expected = 0.5 * p.gravity * 1.0;
        assert!(
            (fallen - expected).abs() / expected < 0.01,
            "fell {fallen}, expected {expected}"
        );
        assert!((q.state().velocity.z + p.gravity).abs() < 1e-9);
    }

    #[test]
    fn drag_gives_the_terminal_velocity() {
        let p = QuadrotorParams::default();
        let mut q = Quadrotor::new(
            p.clone(),
            QuadrotorState::at_rest(DVec3::new(0.0, 0.0, 1000.0), 0.0),
        );
        for _ in 0..(60.0 / 0.002) as usize {
            q.step(&[0.0; 4], 0.002);
        }
        // m g = c1 v + c2 v^2 at terminal speed.
        let (c1, c2, w) = (p.drag_linear, p.drag_quadratic, p.weight_n());
        let vt = (-c1 + (c1 * c1 + 4.0 * c2 * w).sqrt()) / (2.0 * c2);
        let v = -q.state().velocity.z;
        assert!((v - vt).abs() / vt < 0.01, "terminal {v} vs {vt}");
    }

    #[test]
    fn work_done_by_thrust_and_drag_equals_energy_change() {
        let p = QuadrotorParams::default();
        let mut q = Quadrotor::hovering(p.clone(), DVec3::new(0.0, 0.0, 2.0), 0.0);
        let e0 = q.mechanical_energy();
        let mut work = 0.0;
        let w_h = p.hover_rotor_speed();
        for i in 0..2000 {
            // Unequal rotor speeds: the vehicle tilts, climbs and accelerates sideways.
            let k = 1.0 + 0.05 * ((i as f64) * 0.01).sin();
            let cmd = [w_h * k * 1.02, w_h * k, w_h * k * 0.99, w_h * k];
            let before = q.state().position;
            let f = q.step(&cmd, 0.002);
            work += (f.thrust_world + f.drag_world).dot(q.state().position - before);
        }
        let de = q.mechanical_energy() - e0;
        assert!(
            de.abs() > 1.0,
            "the test should move the vehicle: dE = {de}"
        );
        assert!(
            (de - work).abs() < 1e-6 * de.abs().max(1.0),
            "dE {de} vs work {work}"
        );
    }

    #[test]
    fn torque_free_tumbling_conserves_energy_and_momentum() {
        let p = no_drag();
        let mut s = QuadrotorState::at_rest(DVec3::ZERO, 0.0);
        s.angular_velocity = DVec3::new(3.0, 0.5, 6.0);
        let mut q = Quadrotor::new(p, s);
        let (e0, l0) = (q.rotational_energy(), q.angular_momentum_world());
        let layout_torque_free = [0.0; 4];
        for _ in 0..1000 {
            q.step(&layout_torque_free, 0.002);
        }
        let (e1, l1) = (q.rotational_energy(), q.angular_momentum_world());
        assert!((e1 - e0).abs() / e0 < 1e-3, "energy {e0} -> {e1}");
        assert!(
            (l1 - l0).length() / l0.length() < 1e-3,
            "momentum {l0:?} -> {l1:?}"
        );
        // The rate actually changes direction (the intermediate-axis dynamics are exercised).
        assert!((q.state().angular_velocity - DVec3::new(3.0, 0.5, 6.0)).length() > 0.01);
    }

    #[test]
    fn rotor_asymmetry_torques_have_the_right_signs() {
        let p = QuadrotorParams::default();
        let q = Quadrotor::hovering(p.clone(), DVec3::ZERO, 0.0);
        let w = p.hover_rotor_speed();
        // Faster left rotors (FL, RL) roll the vehicle right: positive torque about +x.
        let (_, t) = q.rotor_wrench(&[w * 1.1, w, w, w * 1.1]);
        assert!(t.x > 0.0 && t.y.abs() < 1e-9 && t.z.abs() < 1e-9);
        // Faster rear rotors pitch the nose down: positive torque about +y.
        let (_, t) = q.rotor_wrench(&[w, w, w * 1.1, w * 1.1]);
        assert!(t.y > 0.0 && t.x.abs() < 1e-9);
        // Faster counter-clockwise rotors (FL, RR) yaw the body clockwise (negative z).
        let (_, t) = q.rotor_wrench(&[w * 1.1, w, w * 1.1, w]);
        assert!(t.z < 0.0 && t.x.abs() < 1e-9 && t.y.abs() < 1e-9);
    }
}
