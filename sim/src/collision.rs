//! Crash detection by conservative advancement.
//!
//! Querying the distance to the nearest solid every physics step would cost more than the
//! dynamics. Instead the detector remembers how far the drone could travel before it could
//! possibly touch anything (its clearance minus its radius) and only queries again once the
//! drone has flown that far. This is exact, not approximate: no collision can be missed,
//! because the path flown is at least as long as the straight-line displacement.

use crate::math::DVec3;
use crate::world::World;

/// Watches a sphere of fixed radius moving through a world.
#[derive(Debug, Clone)]
pub struct CrashDetector {
    radius: f64,
    budget: f64,
    last: DVec3,
    queries: u64,
}

/// Farthest distance a single clearance query looks, metres (longer budgets are not needed:
/// the drone re-queries after flying this far).
const MAX_QUERY: f64 = 5.0;

impl CrashDetector {
    /// A detector for a sphere of `radius` metres starting at `position`.
    pub fn new(radius: f64, position: DVec3) -> Self {
        Self {
            radius,
            budget: 0.0,
            last: position,
            queries: 0,
        }
    }

    /// Reports the id of the solid object the sphere touches at `position`, if any.
    pub fn check(&mut self, world: &World, position: DVec3) -> Option<u32> {
        self.budget -= (position - self.last).length();
        self.last = position;
        if self.budget > 0.0 {
            return None;
        }
        self.queries += 1;
        let (d, id) = world.clearance(position, MAX_QUERY);
        if d <= self.radius {
            return Some(id.unwrap_or(0));
        }
        self.budget = d - self.radius;
        None
    }

    /// Clearance queries made so far (for benchmarks).
    pub fn queries(&self) -> u64 {
        self.queries
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::DVec2;
    use crate::world::{ObjectClass, Primitive};
    use aviary_proto::WorldKind;

    #[test]
    fn detects_the_first_touch_and_queries_rarely() {
        let mut w = World::new(WorldKind::ArenaCage, DVec2::ZERO, DVec2::splat(10.0), 1.0);
        let wall = w.add_object(
            ObjectClass::Landmark,
            "wall",
            true,
            DVec3::new(5.0, 5.0, 0.0),
            vec![(
                Primitive::Cuboid {
                    half_extents: [0.1, 5.0, 2.0],
                },
                DVec3::new(5.0, 5.0, 2.0),
                0.0,
                [1.0; 3],
            )],
        );
        w.finish();
        let mut p = DVec3::new(1.0, 5.0, 1.0);
        let mut d = CrashDetector::new(0.2, p);
        let mut hit_at = None;
        for i in 0..10_000 {
            p.x += 0.001;
            if let Some(id) = d.check(&w, p) {
                hit_at = Some((i, id, p.x));
                break;
            }
        }
        let (steps, id, x) = hit_at.expect("must hit the wall");
        assert_eq!(id, wall);
        // The sphere touches the wall face (x = 4.9) when its centre reaches 4.7.
        assert!((x - 4.7).abs() < 0.0015, "hit at {x}");
        assert!(
            d.queries() < steps as u64 / 20,
            "{} queries for {steps} steps",
            d.queries()
        );
    }
}
