//! The same quadrotor model flown as a rapier rigid body through rapier's full pipeline.
//!
//! aviary's episodes integrate the dynamics directly ([`super::Quadrotor`]): a rapier pipeline
//! step costs ~10 us, two orders of magnitude more. This reference exists so tests can check
//! that both integrators agree, and so `aviary bench sim` can report what rapier's pipeline
//! costs on the machine.

use rapier3d_f64::prelude::{
    ColliderBuilder, MassProperties, PhysicsWorld, RigidBodyBuilder, RigidBodyHandle,
};

use crate::math::{DQuat, DVec3};

use super::{Quadrotor, QuadrotorParams, QuadrotorState};

/// A quadrotor whose rigid-body motion rapier integrates.
pub struct RapierQuadrotor {
    world: PhysicsWorld,
    body: RigidBodyHandle,
    /// Holds the parameters and the motor state; its rigid-body state is unused.
    model: Quadrotor,
}

impl RapierQuadrotor {
    /// A vehicle in an empty rapier world (gravity along -z), starting in `state`.
    pub fn new(params: QuadrotorParams, state: QuadrotorState, dt: f64) -> Self {
        let mut world = PhysicsWorld::new();
        world.gravity = DVec3::new(0.0, 0.0, -params.gravity);
        world.integration_parameters.dt = dt;
        let inertia = params.inertia();
        let rb = RigidBodyBuilder::dynamic()
            .pose(rapier3d_f64::math::Pose::from_parts(
                state.position,
                state.attitude,
            ))
            .linvel(state.velocity)
            .angvel(state.attitude * state.angular_velocity)
            .additional_mass_properties(MassProperties::new(DVec3::ZERO, params.mass_kg, inertia))
            .can_sleep(false);
        let collider = ColliderBuilder::ball(params.collision_radius_m).density(0.0);
        let (body, _) = world.insert(rb, collider);
        Self {
            world,
            body,
            model: Quadrotor::new(params, state),
        }
    }

    /// The current state, converted to aviary's convention (body-frame angular velocity).
    pub fn state(&self) -> QuadrotorState {
        let rb = &self.world.bodies[self.body];
        let attitude: DQuat = *rb.rotation();
        QuadrotorState {
            position: rb.translation(),
            velocity: rb.linvel(),
            attitude,
            angular_velocity: attitude.inverse() * rb.angvel(),
            rotor_speeds: self.model.state().rotor_speeds,
        }
    }

    /// Advances one rapier step with the motors commanded to `rotor_commands` (rad/s).
    pub fn step(&mut self, rotor_commands: &[f64; 4]) {
        let dt = self.world.integration_parameters.dt;
        // Advance only the motor lag of the model: zero its rigid-body motion first.
        let mut motor_only = *self.model.state();
        motor_only.velocity = DVec3::ZERO;
        motor_only.angular_velocity = DVec3::ZERO;
        self.model.set_state(motor_only);
        self.model.step(rotor_commands, dt);
        let w = self.model.state().rotor_speeds;

        let s = self.state();
        let (thrust, torque_body) = self.model.rotor_wrench(&w);
        let p = self.model.params();
        let force = s.attitude * DVec3::new(0.0, 0.0, thrust) + self.model.drag(s.velocity);
        let torque = s.attitude * (torque_body - p.drag_angular * s.angular_velocity);
        let rb = &mut self.world.bodies[self.body];
        rb.reset_forces(true);
        rb.reset_torques(true);
        rb.add_force(force, true);
        rb.add_torque(torque, true);
        self.world.step();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::{
        AttitudeGains, FlightController, PositionTracker, Reference, ReferenceSample,
    };

    /// The direct integrator and rapier's pipeline fly the same closed-loop manoeuvre to the
    /// same place: the same forces give the same motion.
    #[test]
    fn direct_integration_agrees_with_rapier() {
        let p = QuadrotorParams::default();
        let dt = 0.002;
        let start = DVec3::new(0.0, 0.0, 2.0);
        let mut direct = Quadrotor::hovering(p.clone(), start, 0.0);
        let mut rapier = RapierQuadrotor::new(p.clone(), *direct.state(), dt);
        let fc = FlightController::new(&p, &AttitudeGains::default());
        let tracker = PositionTracker::default();
        let r = Reference::min_jerk(
            0.0,
            ReferenceSample {
                position: start,
                ..Default::default()
            },
            DVec3::new(1.5, 1.0, 2.5),
            1.0,
            1.5,
        );
        let mut max_gap: f64 = 0.0;
        for i in 0..1000 {
            let s = r.sample(i as f64 * dt);
            // Open-loop comparison: both receive the commands computed from the direct model.
            let cmd = fc.rotor_commands(&direct, &tracker.command(&direct, &s));
            direct.step(&cmd, dt);
            rapier.step(&cmd);
            max_gap = max_gap.max((direct.state().position - rapier.state().position).length());
        }
        let moved = (direct.state().position - start).length();
        assert!(moved > 1.5, "moved {moved}");
        // Rapier integrates semi-implicitly: allow a centimetre over 2 m of flight.
        assert!(max_gap < 0.01, "integrators drifted apart by {max_gap} m");
        let dq = direct
            .state()
            .attitude
            .angle_between(rapier.state().attitude);
        assert!(dq < 0.01, "attitudes differ by {dq} rad");
    }
}
