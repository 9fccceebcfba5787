//! The orchard expert: DDP plans from the privileged state, tracked until the pose is reached;
//! without fruit it orbits the tree (the search the thesis's student learns on its own).

use crate::control::{Reference, ReferenceKnot, ReferenceSample};
use crate::math::{DVec3, wrap_angle};
use crate::world::orchard::Orchard;

use super::ddp::{Cylinder, DdpParams, TeacherPlan, TeacherProblem, solve};

/// Keep-out radius of a tree for a drone of `drone_radius`: its solid canopy core (the trunk
/// lies inside it) plus the drone.
pub fn keep_out_cylinders(orchard: &Orchard, drone_radius: f64) -> Vec<Cylinder> {
    orchard
        .trees
        .iter()
        .map(|t| Cylinder {
            centre: t.base,
            radius: orchard.config.canopy_core_radius_m + drone_radius,
        })
        .collect()
}

/// The teacher's problem from a drone state; `None` without fruit.
pub fn teacher_problem(
    orchard: &Orchard,
    position: DVec3,
    velocity: DVec3,
    yaw: f64,
    drone_radius: f64,
) -> Option<TeacherProblem> {
    let (fruit, pg) = (orchard.fruit?, orchard.pre_grasp?);
    Some(TeacherProblem {
        position,
        velocity,
        yaw,
        goal: pg.position,
        goal_yaw: pg.yaw,
        look_at: fruit.position,
        obstacles: keep_out_cylinders(orchard, drone_radius),
    })
}

/// Plans from a drone state at sim time `t0`.
pub fn plan(
    orchard: &Orchard,
    params: &DdpParams,
    t0: f64,
    position: DVec3,
    velocity: DVec3,
    yaw: f64,
    drone_radius: f64,
) -> Option<TeacherPlan> {
    teacher_problem(orchard, position, velocity, yaw, drone_radius).map(|p| solve(&p, params, t0))
}

/// Distance of the no-fruit expert's orbit outside the canopy, metres.
pub const ORBIT_CLEARANCE_M: f64 = 0.7;

/// One slow orbit around the target tree, facing it, at the current height: the no-fruit
/// expert.
pub fn orbit(orchard: &Orchard, t0: f64, position: DVec3, speed: f64) -> Reference {
    orbit_at(orchard, t0, position, speed, ORBIT_CLEARANCE_M)
}

/// A counter-clockwise orbit (seen from above) around the target tree, facing it, at the
/// current height, `clearance` metres outside the leafy canopy, at `speed` m/s.
pub fn orbit_at(
    orchard: &Orchard,
    t0: f64,
    position: DVec3,
    speed: f64,
    clearance: f64,
) -> Reference {
    let c = orchard.target().base;
    let start = ReferenceSample {
        position,
        yaw: (c.y - position.y).atan2(c.x - position.x),
        ..Default::default()
    };
    orbit_knots(orchard, t0, &start, speed, clearance, 1.0)
}

/// The counter-clockwise orbit of [`orbit_at`] joined from a moving state: the reference
/// starts at `start`'s position, horizontal velocity, heading and heading rate (the drone's
/// measured state) and meets the orbit where a drone flying it would be after the join
/// time, so a plan made afresh from any state along the orbit continues the orbit already
/// flown (what DAgger's labels from visited states need). Starting from the measured
/// heading rate matters: a plan that restarts the turn from rest at every step makes the
/// yaw loop kick the rotors every step, which cost about 3% of lift and let the drone sink
/// about 5 cm/s (measured; the lagging motors are the likely path).
pub fn orbit_from(
    orchard: &Orchard,
    t0: f64,
    start: &ReferenceSample,
    speed: f64,
    clearance: f64,
) -> Reference {
    orbit_knots(orchard, t0, start, speed, clearance, 0.4)
}

fn orbit_knots(
    orchard: &Orchard,
    t0: f64,
    start: &ReferenceSample,
    speed: f64,
    clearance: f64,
    min_join_s: f64,
) -> Reference {
    let (position, velocity) = (start.position, start.velocity);
    let c = orchard.target().base;
    let r = orchard.config.canopy_radius_m + clearance;
    let th_now = (position.y - c.y).atan2(position.x - c.x);
    let start_r = (position.truncate() - c).length();
    let knots_n = 64;
    let period = std::f64::consts::TAU * r / speed;
    let approach = ((start_r - r).abs() / speed).max(min_join_s);
    // Where the orbit is joined: ahead by the arc a drone on it covers meanwhile (none from
    // rest, the expert's original behaviour).
    let th0 = if velocity.length() > 0.0 {
        th_now + speed * approach / r
    } else {
        th_now
    };
    let mut knots = vec![ReferenceKnot {
        t: t0,
        sample: ReferenceSample {
            position,
            velocity: DVec3::new(velocity.x, velocity.y, 0.0),
            yaw: start.yaw,
            yaw_rate: start.yaw_rate,
            ..Default::default()
        },
    }];
    let w = speed / r;
    for k in 0..=knots_n {
        let th = th0 + std::f64::consts::TAU * k as f64 / knots_n as f64;
        let p = DVec3::new(c.x + r * th.cos(), c.y + r * th.sin(), position.z);
        let v = DVec3::new(-th.sin(), th.cos(), 0.0) * speed;
        let a = -DVec3::new(th.cos(), th.sin(), 0.0) * (speed * w);
        let yaw = wrap_angle(th + std::f64::consts::PI);
        knots.push(ReferenceKnot {
            t: t0 + approach + period * k as f64 / knots_n as f64,
            sample: ReferenceSample {
                position: p,
                velocity: v,
                acceleration: a,
                yaw,
                yaw_rate: w,
            },
        });
    }
    Reference::from_knots(knots)
}
