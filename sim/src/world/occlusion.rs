//! How much of the fruit the camera can see: rays from the camera to points spread over the
//! fruit's apparent disc, blocked by anything in between (leaves included).

use crate::math::{DVec3, wrap_angle};

use super::World;

/// Half of the camera's horizontal field of view used to decide "in view", radians
/// (84 deg / 2, drif's camera).
pub const HALF_FOV_RAD: f64 = 42.0 * std::f64::consts::PI / 180.0;

/// Half of the vertical field of view (128x96 at 84 deg horizontal), radians.
pub fn half_vertical_fov() -> f64 {
    (HALF_FOV_RAD.tan() * 96.0 / 128.0).atan()
}

/// Rays cast per estimate (a 16 x 16 grid clipped to the disc gives ~200 samples).
const GRID: usize = 16;

/// The result of an occlusion estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OcclusionEstimate {
    /// Fraction of the fruit's disc hidden, 0..1 (1 when outside the field of view).
    pub fraction: f64,
    /// Whether the fruit centre is inside the camera's field of view.
    pub in_view: bool,
}

/// Occlusion of a fruit (`centre`, `radius`, object `fruit_id`) from a level camera at
/// `camera.0` facing yaw `camera.1`.
pub fn fruit_occlusion(
    world: &World,
    camera: (DVec3, f64),
    centre: DVec3,
    radius: f64,
    fruit_id: u32,
) -> OcclusionEstimate {
    let (eye, yaw) = camera;
    let view = centre - eye;
    let dist = view.length();
    let bearing = wrap_angle(view.y.atan2(view.x) - yaw);
    let elevation = (view.z / view.truncate().length().max(1e-9)).atan();
    let in_view = bearing.abs() < HALF_FOV_RAD && elevation.abs() < half_vertical_fov();
    let fraction = visible_fraction_hidden(world, eye, centre, radius, fruit_id, dist);
    OcclusionEstimate { fraction, in_view }
}

fn visible_fraction_hidden(
    world: &World,
    eye: DVec3,
    centre: DVec3,
    radius: f64,
    fruit_id: u32,
    dist: f64,
) -> f64 {
    let fwd = (centre - eye) / dist;
    let up_hint = if fwd.z.abs() > 0.99 {
        DVec3::X
    } else {
        DVec3::Z
    };
    let right = fwd.cross(up_hint).normalize();
    let up = right.cross(fwd);
    let (mut total, mut blocked) = (0usize, 0usize);
    for i in 0..GRID {
        for j in 0..GRID {
            let u = ((i as f64 + 0.5) / GRID as f64) * 2.0 - 1.0;
            let v = ((j as f64 + 0.5) / GRID as f64) * 2.0 - 1.0;
            if u * u + v * v > 1.0 {
                continue;
            }
            // Points on the disc through the centre facing the camera; slightly shrunk so
            // rim rays do not graze past the sphere.
            let target = centre + (right * u + up * v) * (radius * 0.95);
            let d = target - eye;
            let len = d.length();
            total += 1;
            if world
                .cast_ray_excluding(eye, d / len, len - radius * 0.5, fruit_id)
                .is_some()
            {
                blocked += 1;
            }
        }
    }
    blocked as f64 / total.max(1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::DVec2;
    use crate::world::{ObjectClass, Primitive};
    use aviary_proto::WorldKind;

    #[test]
    fn a_half_covering_wall_hides_half_the_fruit() {
        let mut w = World::new(
            WorldKind::Orchard,
            DVec2::splat(-5.0),
            DVec2::splat(5.0),
            1.0,
        );
        let fruit = DVec3::new(3.0, 0.0, 1.5);
        let fid = w.add_object(
            ObjectClass::Fruit,
            "fruit",
            false,
            fruit,
            vec![(Primitive::Sphere { radius: 0.04 }, fruit, 0.0, [1.0; 3])],
        );
        w.finish();
        let eye = DVec3::new(0.0, 0.0, 1.5);
        let clear = fruit_occlusion(&w, (eye, 0.0), fruit, 0.04, fid);
        assert!(clear.in_view && clear.fraction == 0.0);
        // A thin leaf wall covering y > 0 just in front of the fruit hides half of it.
        let mut w2 = World::new(
            WorldKind::Orchard,
            DVec2::splat(-5.0),
            DVec2::splat(5.0),
            1.0,
        );
        let fid2 = w2.add_object(
            ObjectClass::Fruit,
            "fruit",
            false,
            fruit,
            vec![(Primitive::Sphere { radius: 0.04 }, fruit, 0.0, [1.0; 3])],
        );
        w2.add_object(
            ObjectClass::Leaves,
            "wall",
            false,
            DVec3::new(2.5, 0.5, 1.5),
            vec![(
                Primitive::Cuboid {
                    half_extents: [0.01, 0.5, 0.5],
                },
                DVec3::new(2.5, 0.5, 1.5),
                0.0,
                [0.0; 3],
            )],
        );
        w2.finish();
        let half = fruit_occlusion(&w2, (eye, 0.0), fruit, 0.04, fid2);
        assert!((half.fraction - 0.5).abs() < 0.06, "{}", half.fraction);
        // Looking away: not in view.
        let away = fruit_occlusion(&w, (eye, std::f64::consts::PI), fruit, 0.04, fid);
        assert!(!away.in_view);
    }
}
