//! Orchards: rows of trees (trunk, solid canopy core, soft leaf clusters) and one orange on
//! the target tree, placed to match the episode's scenario.

use rand::RngExt;

use aviary_proto::world::OrchardConfig;
use aviary_proto::{FieldError, OrchardScenario, WorldKind};

use crate::error::SimError;
use crate::math::{DVec2, DVec3, wrap_angle};
use crate::rng::SimRng;

use super::occlusion::{OcclusionEstimate, fruit_occlusion};
use super::{ObjectClass, Primitive, World};

/// One tree.
#[derive(Debug, Clone, PartialEq)]
pub struct Tree {
    /// Base centre of the trunk on the ground, metres.
    pub base: DVec2,
    /// Centre of the canopy, metres.
    pub canopy_centre: DVec3,
    /// Object id of the trunk.
    pub trunk_id: u32,
    /// Object id of the solid canopy core.
    pub core_id: u32,
    /// Object id of the leaves (all clusters are parts of one object).
    pub leaves_id: u32,
}

/// The fruit to approach.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fruit {
    /// Object id.
    pub object_id: u32,
    /// Centre, metres.
    pub position: DVec3,
    /// Radius, metres.
    pub radius: f64,
    /// Horizontal unit vector from the tree axis out through the fruit.
    pub outward: DVec3,
}

/// The pose the drone must reach: in front of the fruit, facing it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PreGrasp {
    /// Position, metres.
    pub position: DVec3,
    /// Heading, radians (towards the fruit).
    pub yaw: f64,
}

/// An orchard episode's world and task geometry.
#[derive(Debug, Clone)]
pub struct Orchard {
    /// Parameters.
    pub config: OrchardConfig,
    /// Scenario the fruit was placed for.
    pub scenario: OrchardScenario,
    /// The trees.
    pub trees: Vec<Tree>,
    /// Index of the target tree in `trees`.
    pub target_tree: usize,
    /// The fruit (none in the `no-fruit` scenario).
    pub fruit: Option<Fruit>,
    /// The pre-grasp pose (none without fruit).
    pub pre_grasp: Option<PreGrasp>,
    /// Start position of the drone, metres.
    pub start_position: DVec3,
    /// Start heading, radians.
    pub start_yaw: f64,
    /// Fruit occlusion seen from the start camera (none without fruit).
    pub occlusion: Option<OcclusionEstimate>,
    /// The geometry.
    pub world: World,
}

/// Checks orchard parameters, naming the first bad field.
pub fn validate_config(c: &OrchardConfig) -> Result<(), FieldError> {
    let positive = [
        ("row_spacing_m", c.row_spacing_m),
        ("tree_spacing_m", c.tree_spacing_m),
        ("trunk_radius_m", c.trunk_radius_m),
        ("canopy_height_m", c.canopy_height_m),
        ("canopy_radius_m", c.canopy_radius_m),
        ("canopy_core_radius_m", c.canopy_core_radius_m),
        ("fruit_radius_m", c.fruit_radius_m),
        ("start_distance_min_m", c.start_distance_min_m),
        ("standoff_m", c.standoff_m),
        ("success_position_m", c.success_position_m),
        ("success_yaw_rad", c.success_yaw_rad),
        ("success_speed_mps", c.success_speed_mps),
        ("action_period_s", c.action_period_s),
        ("time_limit_s", c.time_limit_s),
        ("work_radius_m", c.work_radius_m),
    ];
    for (name, v) in positive {
        if !(v.is_finite() && v > 0.0) {
            return Err(FieldError::new(
                format!("orchard.{name}"),
                format!("must be a positive number, got {v}"),
            ));
        }
    }
    if c.rows == 0 || c.trees_per_row == 0 {
        return Err(FieldError::new(
            "orchard.rows",
            "need at least one row of one tree",
        ));
    }
    if c.canopy_core_radius_m >= c.canopy_radius_m {
        return Err(FieldError::new(
            "orchard.canopy_core_radius_m",
            "must be smaller than canopy_radius_m",
        ));
    }
    if c.canopy_height_m <= c.canopy_radius_m {
        return Err(FieldError::new(
            "orchard.canopy_height_m",
            "the canopy must clear the ground",
        ));
    }
    if c.start_distance_max_m < c.start_distance_min_m {
        return Err(FieldError::new(
            "orchard.start_distance_max_m",
            "must be >= start_distance_min_m",
        ));
    }
    if c.start_distance_min_m < c.canopy_radius_m + 0.5 {
        return Err(FieldError::new(
            "orchard.start_distance_min_m",
            "the drone would start inside the canopy",
        ));
    }
    if 2.0 * c.canopy_radius_m + 1.0 > c.tree_spacing_m.min(c.row_spacing_m) {
        return Err(FieldError::new(
            "orchard.tree_spacing_m",
            "canopies must leave a gap of at least 1 m",
        ));
    }
    if c.work_radius_m <= c.start_distance_max_m {
        return Err(FieldError::new(
            "orchard.work_radius_m",
            "must exceed start_distance_max_m",
        ));
    }
    Ok(())
}

/// Collision radius assumed when checking that the pre-grasp pose is reachable, metres.
const DRONE_RADIUS: f64 = 0.2;
/// Largest occlusion of a `head-on` fruit.
pub const HEAD_ON_MAX_OCCLUSION: f64 = 0.6;
/// Largest occlusion of any fruit seen from its own pre-grasp pose. A fruit buried in the
/// leaves from every side cannot be found or picked by a camera-guided drone (the thesis's
/// simulated oranges are all reachable), so the generator does not place one.
pub const PRE_GRASP_MAX_OCCLUSION: f64 = 0.6;
/// Distance outside the canopy of the ring from which a fruit must be findable, metres: a
/// `hidden` fruit is hidden from the start but visible (as little occluded as a head-on one)
/// from the point of this ring, at the start height, that faces it, so that circling the
/// tree reveals it (the thesis's "search arc, then commit").
pub const SEARCH_RING_CLEARANCE_M: f64 = 0.35;

/// The drone's start for a task around `tree`: in the alley beside the row (rows run along
/// x), facing the tree. Returns the start's azimuth from the tree (radians), its position
/// (metres, world) and yaw (radians).
fn draw_start(config: &OrchardConfig, tree: &Tree, task_rng: &mut SimRng) -> (f64, DVec3, f64) {
    let side = if task_rng.random_bool(0.5) { 1.0 } else { -1.0 };
    let az = side * std::f64::consts::FRAC_PI_2 + task_rng.random_range(-0.7..0.7);
    let dist = task_rng.random_range(config.start_distance_min_m..=config.start_distance_max_m);
    let height = tree.canopy_centre.z + task_rng.random_range(-0.35..0.25);
    let start = DVec3::new(
        tree.base.x + dist * az.cos(),
        tree.base.y + dist * az.sin(),
        height,
    );
    let facing = (tree.base.y - start.y).atan2(tree.base.x - start.x);
    let start_yaw = wrap_angle(facing + task_rng.random_range(-0.15..0.15));
    (az, start, start_yaw)
}

/// The fruit's azimuth relative to the start's as seen from the tree (radians): in front for
/// head-on tasks; otherwise on the far side, or on the near side relying on the leaves to
/// hide it.
fn draw_fruit_azimuth(scenario: OrchardScenario, task_rng: &mut SimRng) -> f64 {
    match scenario {
        OrchardScenario::HeadOn => task_rng.random_range(-0.7..0.7),
        _ => {
            if task_rng.random_bool(0.5) {
                let a = task_rng.random_range(1.6..std::f64::consts::PI);
                if task_rng.random_bool(0.5) { a } else { -a }
            } else {
                task_rng.random_range(-1.0..1.0)
            }
        }
    }
}

/// Whether a hidden fruit (object `fruit_id` at `fruit_pos`) stays out of view (or mostly
/// occluded) from the searching teacher's ring around the canopy at `height` on the fruit's
/// side, where the search would have to find it.
fn unseen_from_search_ring(
    world: &World,
    config: &OrchardConfig,
    tree: &Tree,
    fruit_az: f64,
    height: f64,
    fruit_pos: DVec3,
    fruit_id: u32,
) -> bool {
    let ring = config.canopy_radius_m + SEARCH_RING_CLEARANCE_M;
    let eye = DVec3::new(
        tree.base.x + ring * fruit_az.cos(),
        tree.base.y + ring * fruit_az.sin(),
        height,
    );
    let from_ring = fruit_occlusion(
        world,
        camera_of(eye, wrap_angle(fruit_az + std::f64::consts::PI)),
        fruit_pos,
        config.fruit_radius_m,
        fruit_id,
    );
    !from_ring.in_view || from_ring.fraction >= HEAD_ON_MAX_OCCLUSION
}

impl Orchard {
    /// Generates an orchard and a task for `scenario` from `layout_rng` (trees) and `task_rng`
    /// (fruit and start).
    pub fn generate(
        config: &OrchardConfig,
        scenario: OrchardScenario,
        layout_rng: &mut SimRng,
        task_rng: &mut SimRng,
        seed: u64,
    ) -> Result<Self, SimError> {
        validate_config(config)?;
        const ATTEMPTS: usize = 400;
        let trees_world = build_trees(config, layout_rng);
        let (world0, trees) = trees_world;
        let target_tree = (config.trees_per_row - 1) / 2;
        let tree = trees[target_tree].clone();
        for _ in 0..ATTEMPTS {
            let (az, start, start_yaw) = draw_start(config, &tree, task_rng);
            let height = start.z;
            if scenario == OrchardScenario::NoFruit {
                let mut world = world0.clone();
                world.finish();
                return Ok(Self {
                    config: config.clone(),
                    scenario,
                    trees,
                    target_tree,
                    fruit: None,
                    pre_grasp: None,
                    start_position: start,
                    start_yaw,
                    occlusion: None,
                    world,
                });
            }
            let fruit_az = az + draw_fruit_azimuth(scenario, task_rng);
            let elevation: f64 = task_rng.random_range(-0.45..0.35);
            let depth = task_rng.random_range(0.78..1.0) * config.canopy_radius_m;
            let dir = DVec3::new(
                elevation.cos() * fruit_az.cos(),
                elevation.cos() * fruit_az.sin(),
                elevation.sin(),
            );
            let fruit_pos = tree.canopy_centre + dir * depth;
            let outward = DVec3::new(fruit_az.cos(), fruit_az.sin(), 0.0);
            let pre = fruit_pos + outward * config.standoff_m;
            if pre.z < 0.6 {
                continue;
            }
            let mut world = world0.clone();
            let fruit_id = world.add_object(
                ObjectClass::Fruit,
                "fruit",
                false,
                fruit_pos,
                vec![(
                    Primitive::Sphere {
                        radius: config.fruit_radius_m,
                    },
                    fruit_pos,
                    0.0,
                    [1.0, 0.45, 0.0],
                )],
            );
            world.finish();
            if world.clearance(pre, 2.0).0 < DRONE_RADIUS + 0.15 {
                continue;
            }
            let yaw = (-outward.y).atan2(-outward.x);
            let at_pre_grasp = fruit_occlusion(
                &world,
                camera_of(pre, yaw),
                fruit_pos,
                config.fruit_radius_m,
                fruit_id,
            );
            if at_pre_grasp.fraction > PRE_GRASP_MAX_OCCLUSION {
                continue;
            }
            if scenario == OrchardScenario::Hidden
                && unseen_from_search_ring(
                    &world, config, &tree, fruit_az, height, fruit_pos, fruit_id,
                )
            {
                continue;
            }
            let occ = fruit_occlusion(
                &world,
                camera_of(start, start_yaw),
                fruit_pos,
                config.fruit_radius_m,
                fruit_id,
            );
            let ok = match scenario {
                OrchardScenario::HeadOn => occ.in_view && occ.fraction < HEAD_ON_MAX_OCCLUSION,
                _ => !occ.in_view || occ.fraction >= HEAD_ON_MAX_OCCLUSION,
            };
            if !ok {
                continue;
            }
            let fruit = Fruit {
                object_id: fruit_id,
                position: fruit_pos,
                radius: config.fruit_radius_m,
                outward,
            };
            return Ok(Self {
                config: config.clone(),
                scenario,
                trees,
                target_tree,
                fruit: Some(fruit),
                pre_grasp: Some(PreGrasp { position: pre, yaw }),
                start_position: start,
                start_yaw,
                occlusion: Some(occ),
                world,
            });
        }
        Err(SimError::Generation {
            what: "orchard task",
            attempts: ATTEMPTS,
            seed,
        })
    }

    /// The target tree.
    pub fn target(&self) -> &Tree {
        &self.trees[self.target_tree]
    }
}

/// The camera pose used for occlusion at the start: the body origin, level, facing `yaw`.
pub fn camera_of(position: DVec3, yaw: f64) -> (DVec3, f64) {
    (position, yaw)
}

fn build_trees(c: &OrchardConfig, rng: &mut SimRng) -> (World, Vec<Tree>) {
    let len_x = (c.trees_per_row.max(1) - 1) as f64 * c.tree_spacing_m;
    let len_y = (c.rows.max(1) - 1) as f64 * c.row_spacing_m;
    let pad = c.work_radius_m;
    let mut world = World::new(
        WorldKind::Orchard,
        DVec2::new(-pad, -pad),
        DVec2::new(len_x + pad, len_y + pad),
        2.0,
    );
    let mut trees = Vec::new();
    for row in 0..c.rows {
        for i in 0..c.trees_per_row {
            let jitter = DVec2::new(rng.random_range(-0.15..0.15), rng.random_range(-0.15..0.15));
            let base =
                DVec2::new(i as f64 * c.tree_spacing_m, row as f64 * c.row_spacing_m) + jitter;
            let h = c.canopy_height_m + rng.random_range(-0.1..0.1);
            let centre = DVec3::new(base.x, base.y, h);
            let name = format!("tree-{}", trees.len());
            let trunk_id = world.add_object(
                ObjectClass::Trunk,
                &format!("{name}-trunk"),
                true,
                DVec3::new(base.x, base.y, 0.0),
                vec![(
                    Primitive::Cylinder {
                        radius: c.trunk_radius_m,
                        half_height: h * 0.5,
                    },
                    DVec3::new(base.x, base.y, h * 0.5),
                    0.0,
                    [0.35, 0.22, 0.12],
                )],
            );
            let core_id = world.add_object(
                ObjectClass::Canopy,
                &format!("{name}-core"),
                true,
                centre,
                vec![(
                    Primitive::Sphere {
                        radius: c.canopy_core_radius_m,
                    },
                    centre,
                    0.0,
                    [0.10, 0.28, 0.08],
                )],
            );
            let mut clusters = Vec::with_capacity(c.leaf_clusters);
            for _ in 0..c.leaf_clusters {
                // Uniform direction on the sphere, then a shell between core and outer radius.
                let z: f64 = rng.random_range(-0.85..1.0);
                let phi = rng.random_range(0.0..std::f64::consts::TAU);
                let rxy = (1.0 - z * z).sqrt();
                let dir = DVec3::new(rxy * phi.cos(), rxy * phi.sin(), z);
                let r_leaf = rng.random_range(0.17..0.3) * c.canopy_radius_m / 0.95;
                let shell =
                    rng.random_range(c.canopy_core_radius_m..(c.canopy_radius_m - r_leaf * 0.6));
                let shade = rng.random_range(0.8..1.15) as f32;
                clusters.push((
                    Primitive::Sphere { radius: r_leaf },
                    centre + dir * shell,
                    0.0,
                    [0.16 * shade, 0.45 * shade, 0.12 * shade],
                ));
            }
            let leaves_id = world.add_object(
                ObjectClass::Leaves,
                &format!("{name}-leaves"),
                false,
                centre,
                clusters,
            );
            trees.push(Tree {
                base,
                canopy_centre: centre,
                trunk_id,
                core_id,
                leaves_id,
            });
        }
    }
    (world, trees)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::stream;

    fn make(scenario: OrchardScenario, seed: u64) -> Orchard {
        Orchard::generate(
            &OrchardConfig::default(),
            scenario,
            &mut stream(seed, 1),
            &mut stream(seed, 2),
            seed,
        )
        .expect("orchard")
    }

    #[test]
    fn scenarios_place_the_fruit_as_named() {
        for seed in 0..30 {
            let o = make(OrchardScenario::HeadOn, seed);
            let occ = o.occlusion.expect("occlusion");
            assert!(occ.in_view && occ.fraction < HEAD_ON_MAX_OCCLUSION);
            let h = make(OrchardScenario::Hidden, seed);
            let occ = h.occlusion.expect("occlusion");
            assert!(!occ.in_view || occ.fraction >= HEAD_ON_MAX_OCCLUSION);
            // Hidden from the start, but visible from where it is picked.
            for o in [&o, &h] {
                let (fruit, pg) = (o.fruit.expect("fruit"), o.pre_grasp.expect("pre-grasp"));
                let at_pg = fruit_occlusion(
                    &o.world,
                    camera_of(pg.position, pg.yaw),
                    fruit.position,
                    fruit.radius,
                    fruit.object_id,
                );
                assert!(at_pg.in_view && at_pg.fraction <= PRE_GRASP_MAX_OCCLUSION);
            }
            let n = make(OrchardScenario::NoFruit, seed);
            assert!(n.fruit.is_none() && n.pre_grasp.is_none());
            assert!(
                !n.world
                    .objects
                    .iter()
                    .any(|o| o.class == ObjectClass::Fruit)
            );
        }
    }

    #[test]
    fn start_and_pre_grasp_are_clear_of_solids() {
        for seed in 0..30 {
            let o = make(
                if seed % 2 == 0 {
                    OrchardScenario::HeadOn
                } else {
                    OrchardScenario::Hidden
                },
                seed,
            );
            assert!(o.world.clearance(o.start_position, 5.0).0 > 0.5);
            let pg = o.pre_grasp.expect("pre-grasp");
            assert!(o.world.clearance(pg.position, 5.0).0 > 0.3);
            let fruit = o.fruit.expect("fruit");
            // The pre-grasp pose faces the fruit from `standoff_m` away.
            let to_fruit = fruit.position - pg.position;
            assert!((to_fruit.length() - o.config.standoff_m).abs() < 1e-9);
            assert!(wrap_angle(to_fruit.y.atan2(to_fruit.x) - pg.yaw).abs() < 1e-9);
        }
    }
}
