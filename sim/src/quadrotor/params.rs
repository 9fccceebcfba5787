//! Physical parameters of a quadrotor (SI units).

use serde::{Deserialize, Serialize};

use crate::math::DVec3;

/// Physical parameters. The defaults describe a ~1.3 kg, 450 mm-class quadcopter with 10-inch
/// propellers: hover at ~610 rad/s per rotor, thrust-to-weight ~3.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QuadrotorParams {
    /// Total mass, kg.
    pub mass_kg: f64,
    /// Principal moments of inertia about body x, y, z, kg m^2.
    pub inertia_kg_m2: [f64; 3],
    /// Distance from the centre of mass to each rotor hub, metres (X configuration).
    pub arm_length_m: f64,
    /// Thrust coefficient: rotor thrust = `k_f * w^2`, N / (rad/s)^2.
    pub thrust_coefficient: f64,
    /// Drag-torque coefficient: rotor yaw torque = `k_m * w^2`, N m / (rad/s)^2.
    pub torque_coefficient: f64,
    /// First-order motor time constant, seconds.
    pub motor_time_constant_s: f64,
    /// Lowest rotor speed the motors hold while armed, rad/s.
    pub rotor_speed_min: f64,
    /// Highest rotor speed, rad/s.
    pub rotor_speed_max: f64,
    /// Linear translational drag, N per (m/s).
    pub drag_linear: f64,
    /// Quadratic translational drag, N per (m/s)^2.
    pub drag_quadratic: f64,
    /// Linear rotational drag, N m per (rad/s).
    pub drag_angular: f64,
    /// Gravitational acceleration, m/s^2.
    pub gravity: f64,
    /// Radius of the sphere used for collisions, metres (props included).
    pub collision_radius_m: f64,
}

impl Default for QuadrotorParams {
    fn default() -> Self {
        Self {
            mass_kg: 1.3,
            inertia_kg_m2: [0.0125, 0.0125, 0.0230],
            arm_length_m: 0.225,
            thrust_coefficient: 8.5e-6,
            torque_coefficient: 1.36e-7,
            motor_time_constant_s: 0.03,
            rotor_speed_min: 80.0,
            rotor_speed_max: 1100.0,
            drag_linear: 0.12,
            drag_quadratic: 0.05,
            drag_angular: 0.002,
            gravity: 9.81,
            collision_radius_m: 0.2,
        }
    }
}

/// Rotor positions (body FLU, metres) and spin directions (+1 = counter-clockwise seen from
/// above) in the X configuration: front-left, front-right, rear-right, rear-left.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RotorLayout {
    /// Rotor hub positions in the body frame.
    pub positions: [DVec3; 4],
    /// Spin direction of each rotor.
    pub spins: [f64; 4],
}

impl QuadrotorParams {
    /// The X-configuration rotor layout.
    pub fn rotor_layout(&self) -> RotorLayout {
        let d = self.arm_length_m / std::f64::consts::SQRT_2;
        RotorLayout {
            positions: [
                DVec3::new(d, d, 0.0),
                DVec3::new(d, -d, 0.0),
                DVec3::new(-d, -d, 0.0),
                DVec3::new(-d, d, 0.0),
            ],
            spins: [1.0, -1.0, 1.0, -1.0],
        }
    }

    /// Weight, newtons.
    pub fn weight_n(&self) -> f64 {
        self.mass_kg * self.gravity
    }

    /// Rotor speed at which four rotors together carry the weight, rad/s.
    pub fn hover_rotor_speed(&self) -> f64 {
        (self.weight_n() / (4.0 * self.thrust_coefficient)).sqrt()
    }

    /// Largest total thrust, newtons.
    pub fn max_thrust_n(&self) -> f64 {
        4.0 * self.thrust_coefficient * self.rotor_speed_max * self.rotor_speed_max
    }

    /// Inertia as a vector of principal moments.
    pub fn inertia(&self) -> DVec3 {
        DVec3::from_array(self.inertia_kg_m2)
    }

    /// Checks that the parameters describe a physical, flyable vehicle.
    pub fn validate(&self) -> Result<(), aviary_proto::FieldError> {
        use aviary_proto::FieldError;
        let positive = [
            ("mass_kg", self.mass_kg),
            ("arm_length_m", self.arm_length_m),
            ("thrust_coefficient", self.thrust_coefficient),
            ("torque_coefficient", self.torque_coefficient),
            ("motor_time_constant_s", self.motor_time_constant_s),
            ("rotor_speed_max", self.rotor_speed_max),
            ("gravity", self.gravity),
            ("collision_radius_m", self.collision_radius_m),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(FieldError::new(
                    name,
                    format!("must be a positive number, got {v}"),
                ));
            }
        }
        for (i, v) in self.inertia_kg_m2.iter().enumerate() {
            if !(v.is_finite() && *v > 0.0) {
                return Err(FieldError::new(
                    format!("inertia_kg_m2[{i}]"),
                    "must be positive",
                ));
            }
        }
        for (name, v) in [
            ("drag_linear", self.drag_linear),
            ("drag_quadratic", self.drag_quadratic),
            ("drag_angular", self.drag_angular),
            ("rotor_speed_min", self.rotor_speed_min),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(FieldError::new(name, format!("must be >= 0, got {v}")));
            }
        }
        if self.rotor_speed_min >= self.rotor_speed_max {
            return Err(FieldError::new(
                "rotor_speed_min",
                "must be below rotor_speed_max",
            ));
        }
        if self.max_thrust_n() < 1.2 * self.weight_n() {
            return Err(FieldError::new(
                "rotor_speed_max",
                "the rotors cannot lift 1.2 times the weight at this speed",
            ));
        }
        Ok(())
    }
}
