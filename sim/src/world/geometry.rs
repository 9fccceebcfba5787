//! The [`World`] container and its geometric queries.

use rapier3d_f64::parry::query::DefaultQueryDispatcher;
use rapier3d_f64::prelude::{
    BroadPhaseBvh, Collider, ColliderBuilder, ColliderHandle, ColliderSet, IntegrationParameters,
    QueryFilter, Ray, RigidBodySet,
};

use aviary_proto::WorldKind;
use aviary_proto::world::ObjectInfo;

use crate::math::{DQuat, DVec2, DVec3};

/// A geometric primitive. Cylinders and cones stand along world z (cones point up); cuboids
/// may be rotated about z.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Primitive {
    /// A box with the given half extents (x, y, z), metres.
    Cuboid {
        /// Half extents, metres.
        half_extents: [f64; 3],
    },
    /// An upright cylinder.
    Cylinder {
        /// Radius, metres.
        radius: f64,
        /// Half of the height, metres.
        half_height: f64,
    },
    /// A sphere.
    Sphere {
        /// Radius, metres.
        radius: f64,
    },
    /// An upright cone, apex up.
    Cone {
        /// Base radius, metres.
        radius: f64,
        /// Half of the height, metres.
        half_height: f64,
    },
}

impl Primitive {
    /// Largest horizontal distance from the axis to the surface, metres (cuboids: half
    /// diagonal).
    pub fn horizontal_radius(&self) -> f64 {
        match *self {
            Primitive::Cuboid { half_extents: h } => (h[0] * h[0] + h[1] * h[1]).sqrt(),
            Primitive::Cylinder { radius, .. } | Primitive::Cone { radius, .. } => radius,
            Primitive::Sphere { radius } => radius,
        }
    }

    /// Half of the vertical extent, metres.
    pub fn half_height(&self) -> f64 {
        match *self {
            Primitive::Cuboid { half_extents: h } => h[2],
            Primitive::Cylinder { half_height, .. } | Primitive::Cone { half_height, .. } => {
                half_height
            }
            Primitive::Sphere { radius } => radius,
        }
    }

    /// The primitive with every dimension multiplied by `k`.
    pub fn scaled(&self, k: f64) -> Self {
        match *self {
            Primitive::Cuboid { half_extents: h } => Primitive::Cuboid {
                half_extents: [h[0] * k, h[1] * k, h[2] * k],
            },
            Primitive::Cylinder {
                radius,
                half_height,
            } => Primitive::Cylinder {
                radius: radius * k,
                half_height: half_height * k,
            },
            Primitive::Sphere { radius } => Primitive::Sphere { radius: radius * k },
            Primitive::Cone {
                radius,
                half_height,
            } => Primitive::Cone {
                radius: radius * k,
                half_height: half_height * k,
            },
        }
    }

    fn collider(&self) -> ColliderBuilder {
        match *self {
            Primitive::Cuboid { half_extents: h } => ColliderBuilder::cuboid(h[0], h[1], h[2]),
            Primitive::Cylinder {
                radius,
                half_height,
            } => ColliderBuilder::cylinder(half_height, radius),
            Primitive::Sphere { radius } => ColliderBuilder::ball(radius),
            Primitive::Cone {
                radius,
                half_height,
            } => ColliderBuilder::cone(half_height, radius),
        }
    }

    /// Rotation from the primitive's rapier frame to the world: parry's cylinders and cones
    /// stand along y, aviary's along z.
    fn base_rotation(&self) -> DQuat {
        match self {
            Primitive::Cylinder { .. } | Primitive::Cone { .. } => {
                DQuat::from_rotation_x(std::f64::consts::FRAC_PI_2)
            }
            _ => DQuat::IDENTITY,
        }
    }
}

/// Semantic class of an object (the renderer's mask classes).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ObjectClass {
    /// The ground plane.
    Ground,
    /// An arena landmark.
    Landmark,
    /// A tree trunk.
    Trunk,
    /// The solid core of a canopy (branches).
    Canopy,
    /// A leaf cluster (soft).
    Leaves,
    /// A fruit (soft: the gripper, not the airframe, touches it).
    Fruit,
}

impl ObjectClass {
    /// The class name used in logs and [`ObjectInfo::class`].
    pub fn as_str(&self) -> &'static str {
        match self {
            ObjectClass::Ground => "ground",
            ObjectClass::Landmark => "landmark",
            ObjectClass::Trunk => "trunk",
            ObjectClass::Canopy => "canopy",
            ObjectClass::Leaves => "leaves",
            ObjectClass::Fruit => "fruit",
        }
    }
}

/// One primitive of an object, placed in the world.
#[derive(Debug, Clone, PartialEq)]
pub struct Part {
    /// Shape and size.
    pub primitive: Primitive,
    /// Centre, world frame, metres.
    pub position: DVec3,
    /// Rotation about world z, radians (cuboids).
    pub yaw: f64,
    /// Linear RGB colour, 0..1.
    pub colour: [f32; 3],
    /// Its collider.
    pub collider: ColliderHandle,
}

/// An object: metadata plus the parts it is built from.
#[derive(Debug, Clone, PartialEq)]
pub struct WorldObject {
    /// Instance id (index + 1; 0 means "nothing", e.g. sky).
    pub id: u32,
    /// Semantic class.
    pub class: ObjectClass,
    /// Name (`planter`, `tree-2`, `fruit`).
    pub name: String,
    /// Whether touching it is a crash.
    pub solid: bool,
    /// Reference point: base centre (landmarks, trees) or centre (fruit, leaves), metres.
    pub position: DVec3,
    /// Footprint radius on the ground plane, metres.
    pub footprint_radius: f64,
    /// Height of the top above the ground, metres.
    pub top: f64,
    /// Its primitives.
    pub parts: Vec<Part>,
}

/// A ray-cast result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayHit {
    /// Id of the object hit.
    pub object_id: u32,
    /// Distance along the (unit) ray, metres.
    pub distance: f64,
}

/// Static world geometry and its objects.
#[derive(Clone)]
pub struct World {
    /// World family.
    pub kind: WorldKind,
    /// The objects; `objects[i].id == i + 1`.
    pub objects: Vec<WorldObject>,
    /// Lower corner of the area of interest on the ground plane, metres.
    pub bounds_min: DVec2,
    /// Upper corner of the area of interest, metres.
    pub bounds_max: DVec2,
    colliders: ColliderSet,
    bodies: RigidBodySet,
    bvh: BroadPhaseBvh,
    dirty: bool,
}

impl std::fmt::Debug for World {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("World")
            .field("kind", &self.kind)
            .field("objects", &self.objects.len())
            .finish()
    }
}

/// Collider user data layout: the object id.
fn object_id_of(c: &Collider) -> u32 {
    c.user_data as u32
}

impl World {
    /// An empty world over `[min, max]` with a ground slab under it (top face at z = 0,
    /// extending `margin` metres beyond the bounds).
    pub fn new(kind: WorldKind, bounds_min: DVec2, bounds_max: DVec2, margin: f64) -> Self {
        let mut w = Self::without_ground(kind, bounds_min, bounds_max);
        let half = (bounds_max - bounds_min) * 0.5 + DVec2::splat(margin);
        let centre = (bounds_max + bounds_min) * 0.5;
        let thickness = 0.5;
        w.add_object(
            ObjectClass::Ground,
            "ground",
            true,
            DVec3::new(centre.x, centre.y, 0.0),
            vec![(
                Primitive::Cuboid {
                    half_extents: [half.x, half.y, thickness],
                },
                DVec3::new(centre.x, centre.y, -thickness),
                0.0,
                [0.35, 0.45, 0.25],
            )],
        );
        w
    }

    /// A world with no objects at all, not even ground (e.g. the object layer of an
    /// augmented-reality composite).
    pub fn without_ground(kind: WorldKind, bounds_min: DVec2, bounds_max: DVec2) -> Self {
        Self {
            kind,
            objects: Vec::new(),
            bounds_min,
            bounds_max,
            colliders: ColliderSet::new(),
            bodies: RigidBodySet::new(),
            bvh: BroadPhaseBvh::new(),
            dirty: true,
        }
    }

    /// Adds an object made of `parts` (`(primitive, world centre, yaw, colour)`) and returns
    /// its id.
    pub fn add_object(
        &mut self,
        class: ObjectClass,
        name: &str,
        solid: bool,
        position: DVec3,
        parts: Vec<(Primitive, DVec3, f64, [f32; 3])>,
    ) -> u32 {
        let id = self.objects.len() as u32 + 1;
        let mut placed = Vec::with_capacity(parts.len());
        let mut footprint: f64 = 0.0;
        let mut top: f64 = 0.0;
        for (primitive, centre, yaw, colour) in parts {
            let rotation = DQuat::from_rotation_z(yaw) * primitive.base_rotation();
            let collider = primitive
                .collider()
                .position(rapier3d_f64::math::Pose::from_parts(centre, rotation))
                .sensor(!solid)
                .user_data(id as u128)
                .build();
            let handle = self.colliders.insert(collider);
            let offset = DVec2::new(centre.x - position.x, centre.y - position.y).length();
            footprint = footprint.max(offset + primitive.horizontal_radius());
            top = top.max(centre.z + primitive.half_height());
            placed.push(Part {
                primitive,
                position: centre,
                yaw,
                colour,
                collider: handle,
            });
        }
        self.objects.push(WorldObject {
            id,
            class,
            name: name.to_string(),
            solid,
            position,
            footprint_radius: footprint,
            top,
            parts: placed,
        });
        self.dirty = true;
        id
    }

    /// Builds the bounding-volume hierarchy; queries need it. Called by the world builders.
    pub fn finish(&mut self) {
        if !self.dirty {
            return;
        }
        let params = IntegrationParameters::default();
        for (handle, c) in self.colliders.iter() {
            self.bvh.set_aabb(&params, handle, c.compute_aabb());
        }
        self.dirty = false;
    }

    /// The object with id `id`.
    pub fn object(&self, id: u32) -> Option<&WorldObject> {
        id.checked_sub(1).and_then(|i| self.objects.get(i as usize))
    }

    /// Side lengths of the bounds, metres.
    pub fn size(&self) -> DVec2 {
        self.bounds_max - self.bounds_min
    }

    fn pipeline<'a>(&'a self, filter: QueryFilter<'a>) -> rapier3d_f64::prelude::QueryPipeline<'a> {
        debug_assert!(!self.dirty, "World::finish was not called");
        self.bvh.as_query_pipeline(
            &DefaultQueryDispatcher,
            &self.bodies,
            &self.colliders,
            filter,
        )
    }

    /// Distance from `p` to the nearest solid surface, metres (0 inside a solid), and the id
    /// of that object. `max_dist` bounds the search; beyond it returns `(max_dist, None)`.
    pub fn clearance(&self, p: DVec3, max_dist: f64) -> (f64, Option<u32>) {
        let filter = QueryFilter::default().exclude_sensors();
        match self.pipeline(filter).project_point(p, max_dist, true) {
            Some((h, proj)) => {
                let id = self.colliders.get(h).map(object_id_of);
                if proj.is_inside {
                    (0.0, id)
                } else {
                    ((p - proj.point).length().min(max_dist), id)
                }
            }
            None => (max_dist, None),
        }
    }

    /// The first object along the ray from `origin` in unit direction `dir`, within
    /// `max_dist`. Soft objects (leaves, fruit) count when `include_soft`.
    pub fn cast_ray(
        &self,
        origin: DVec3,
        dir: DVec3,
        max_dist: f64,
        include_soft: bool,
    ) -> Option<RayHit> {
        let filter = if include_soft {
            QueryFilter::default()
        } else {
            QueryFilter::default().exclude_sensors()
        };
        let ray = Ray::new(origin, dir);
        let (h, toi) = self.pipeline(filter).cast_ray(&ray, max_dist, true)?;
        let c = self.colliders.get(h)?;
        Some(RayHit {
            object_id: object_id_of(c),
            distance: toi,
        })
    }

    /// The first hit along the ray, ignoring the object `skip` (e.g. the fruit being looked
    /// at).
    pub fn cast_ray_excluding(
        &self,
        origin: DVec3,
        dir: DVec3,
        max_dist: f64,
        skip: u32,
    ) -> Option<RayHit> {
        let predicate = move |_h: ColliderHandle, c: &Collider| object_id_of(c) != skip;
        let filter = QueryFilter::default().predicate(&predicate);
        let ray = Ray::new(origin, dir);
        let (h, toi) = self.pipeline(filter).cast_ray(&ray, max_dist, true)?;
        let c = self.colliders.get(h)?;
        Some(RayHit {
            object_id: object_id_of(c),
            distance: toi,
        })
    }

    /// The objects as log records.
    pub fn object_infos(&self) -> Vec<ObjectInfo> {
        self.objects
            .iter()
            .map(|o| ObjectInfo {
                id: o.id,
                class: o.class.as_str().to_string(),
                name: o.name.clone(),
                position: o.position.to_array(),
                footprint_radius_m: o.footprint_radius,
                top_m: o.top,
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn world_with_pillar() -> World {
        let mut w = World::new(WorldKind::ArenaCage, DVec2::ZERO, DVec2::splat(4.0), 1.0);
        w.add_object(
            ObjectClass::Landmark,
            "pillar",
            true,
            DVec3::new(2.0, 2.0, 0.0),
            vec![(
                Primitive::Cylinder {
                    radius: 0.2,
                    half_height: 0.5,
                },
                DVec3::new(2.0, 2.0, 0.5),
                0.0,
                [1.0; 3],
            )],
        );
        w.add_object(
            ObjectClass::Leaves,
            "leaves",
            false,
            DVec3::new(1.0, 1.0, 1.0),
            vec![(
                Primitive::Sphere { radius: 0.3 },
                DVec3::new(1.0, 1.0, 1.0),
                0.0,
                [0.0, 1.0, 0.0],
            )],
        );
        w.finish();
        w
    }

    #[test]
    fn clearance_measures_distance_to_solids_only() {
        let w = world_with_pillar();
        // Beside the upright cylinder: 0.5 m from its axis, 0.3 m from its surface.
        let (d, id) = w.clearance(DVec3::new(2.5, 2.0, 0.5), 10.0);
        assert!((d - 0.3).abs() < 1e-9, "{d}");
        assert_eq!(id, Some(2));
        // Above the ground, far from the pillar: height above ground.
        let (d, id) = w.clearance(DVec3::new(0.5, 3.5, 0.7), 10.0);
        assert!((d - 0.7).abs() < 1e-9, "{d}");
        assert_eq!(id, Some(1));
        // Inside the leaves is not inside a solid.
        let (d, _) = w.clearance(DVec3::new(1.0, 1.0, 1.0), 10.0);
        assert!((d - 1.0).abs() < 1e-9);
        // Inside the pillar.
        assert_eq!(w.clearance(DVec3::new(2.0, 2.0, 0.5), 10.0).0, 0.0);
    }

    #[test]
    fn rays_see_soft_objects_only_when_asked() {
        let w = world_with_pillar();
        let origin = DVec3::new(0.0, 1.0, 1.0);
        let hit = w
            .cast_ray(origin, DVec3::X, 10.0, true)
            .map(|h| (h.object_id, h.distance));
        assert_eq!(hit.map(|h| h.0), Some(3));
        assert!((hit.map_or(0.0, |h| h.1) - 0.7).abs() < 1e-9);
        assert!(w.cast_ray(origin, DVec3::X, 10.0, false).is_none());
        let down = w.cast_ray(DVec3::new(2.0, 2.0, 3.0), DVec3::NEG_Z, 10.0, false);
        assert_eq!(down.map(|h| h.object_id), Some(2));
        assert!((down.map_or(0.0, |h| h.distance) - 2.0).abs() < 1e-9);
        let skip = w.cast_ray_excluding(origin, DVec3::X, 10.0, 3);
        assert!(skip.is_none());
    }
}
