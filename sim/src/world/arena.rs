//! Landmark arenas: a square area with landmarks from the catalogue placed from a seed.

use rand::RngExt;
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};

use aviary_proto::world::ArenaConfig;
use aviary_proto::{FieldError, WorldKind};

use crate::error::SimError;
use crate::math::{DVec2, DVec3, rotate2};
use crate::rng::SimRng;

use super::landmarks::{self, CATALOGUE, LandmarkDef};
use super::{ObjectClass, World};

/// A landmark placed in an arena.
#[derive(Debug, Clone, PartialEq)]
pub struct Landmark {
    /// Id of its object in the world.
    pub object_id: u32,
    /// Its catalogue entry.
    pub def: &'static LandmarkDef,
    /// Base centre on the ground plane, metres.
    pub position: DVec2,
    /// Rotation about z, radians.
    pub yaw: f64,
    /// Footprint radius (scaled), metres.
    pub radius: f64,
    /// Height (scaled), metres.
    pub height: f64,
}

/// Where one landmark stands: the serialised form of a layout (instruction datasets carry
/// these so crowdsourced instructions can be flown in the world they were written for).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PlacedLandmark {
    /// Catalogue name.
    pub name: String,
    /// Base centre `[x, y]`, metres in world ENU.
    pub position: [f64; 2],
    /// Rotation about z, radians.
    #[serde(default)]
    pub yaw: f64,
}

/// An arena: its parameters, landmarks and world geometry.
#[derive(Debug, Clone)]
pub struct Arena {
    /// Parameters.
    pub config: ArenaConfig,
    /// Placed landmarks.
    pub landmarks: Vec<Landmark>,
    /// The geometry.
    pub world: World,
}

/// Adds catalogue landmark `def` to `world` with its base centre at `position`, rotated by
/// `yaw` radians and scaled by `scale`; returns its object id.
pub fn place_landmark(
    world: &mut World,
    def: &LandmarkDef,
    position: DVec2,
    yaw: f64,
    scale: f64,
) -> u32 {
    let parts = def
        .parts
        .iter()
        .map(|part| {
            let off = rotate2(DVec2::new(part.at[0], part.at[1]) * scale, yaw);
            let centre = DVec3::new(position.x + off.x, position.y + off.y, part.at[2] * scale);
            (part.shape.scaled(scale), centre, yaw, part.colour)
        })
        .collect();
    world.add_object(
        ObjectClass::Landmark,
        def.name,
        true,
        DVec3::new(position.x, position.y, 0.0),
        parts,
    )
}

/// Checks arena parameters, naming the first bad field.
pub fn validate_config(c: &ArenaConfig) -> Result<(), FieldError> {
    let positive = [
        ("size_m", c.size_m),
        ("landmark_scale", c.landmark_scale),
        ("flight_height_m", c.flight_height_m),
        ("max_forward_speed", c.max_forward_speed),
        ("max_yaw_rate", c.max_yaw_rate),
        ("action_period_s", c.action_period_s),
        ("left_path_m", c.left_path_m),
        ("success_fraction", c.success_fraction),
    ];
    for (name, v) in positive {
        if !(v.is_finite() && v > 0.0) {
            return Err(FieldError::new(
                format!("arena.{name}"),
                format!("must be a positive number, got {v}"),
            ));
        }
    }
    if !(c.min_gap_m.is_finite() && c.min_gap_m >= 0.0) {
        return Err(FieldError::new("arena.min_gap_m", "must be >= 0"));
    }
    if c.landmark_pool == 0 || c.landmark_pool > CATALOGUE.len() {
        return Err(FieldError::new(
            "arena.landmark_pool",
            format!("must be 1..={}", CATALOGUE.len()),
        ));
    }
    if c.landmarks_min == 0 || c.landmarks_min > c.landmarks_max {
        return Err(FieldError::new(
            "arena.landmarks_min",
            "must be >= 1 and <= landmarks_max",
        ));
    }
    let available = landmarks::pool(c.landmark_set, c.landmark_pool).len();
    if c.landmarks_max > available {
        return Err(FieldError::new(
            "arena.landmarks_max",
            format!(
                "cannot exceed the {available} landmarks of landmark_pool {} and landmark_set {}",
                c.landmark_pool,
                c.landmark_set.as_str()
            ),
        ));
    }
    if c.horizon_actions == 0 {
        return Err(FieldError::new("arena.horizon_actions", "must be >= 1"));
    }
    if !(c.start_heading_noise_deg.is_finite()
        && (0.0..=180.0).contains(&c.start_heading_noise_deg))
    {
        return Err(FieldError::new(
            "arena.start_heading_noise_deg",
            format!(
                "must be between 0 and 180, got {}",
                c.start_heading_noise_deg
            ),
        ));
    }
    if c.segments_min == 0 || c.segments_min > c.segments_max || c.segments_max > 4 {
        return Err(FieldError::new(
            "arena.segments_min",
            "need 1 <= segments_min <= segments_max <= 4",
        ));
    }
    Ok(())
}

impl Arena {
    /// Generates a layout from `rng`: a random number of distinct landmarks at random
    /// positions and headings, at least `min_gap_m` apart and from the walls.
    pub fn generate(
        kind: WorldKind,
        config: &ArenaConfig,
        rng: &mut SimRng,
        seed: u64,
    ) -> Result<Self, SimError> {
        validate_config(config)?;
        const ATTEMPTS: usize = 200;
        for _ in 0..ATTEMPTS {
            let n = rng.random_range(config.landmarks_min..=config.landmarks_max);
            let mut pool = landmarks::pool(config.landmark_set, config.landmark_pool);
            pool.shuffle(rng);
            let mut placed: Vec<PlacedLandmark> = Vec::with_capacity(n);
            let mut discs: Vec<(DVec2, f64)> = Vec::with_capacity(n);
            'landmarks: for &def in pool.iter().take(n) {
                let r = def.footprint_radius() * config.landmark_scale;
                let lo = r + config.min_gap_m;
                let hi = config.size_m - lo;
                if hi <= lo {
                    continue;
                }
                for _ in 0..100 {
                    let p = DVec2::new(rng.random_range(lo..hi), rng.random_range(lo..hi));
                    if discs
                        .iter()
                        .all(|(q, rq)| (p - *q).length() >= r + rq + config.min_gap_m)
                    {
                        discs.push((p, r));
                        let yaw = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
                        placed.push(PlacedLandmark {
                            name: def.name.to_string(),
                            position: p.to_array(),
                            yaw,
                        });
                        continue 'landmarks;
                    }
                }
            }
            if placed.len() == n {
                return Self::from_placements(kind, config, &placed);
            }
        }
        Err(SimError::Generation {
            what: "arena layout",
            attempts: ATTEMPTS,
            seed,
        })
    }

    /// Builds an arena from explicit placements (e.g. from an instruction dataset).
    pub fn from_placements(
        kind: WorldKind,
        config: &ArenaConfig,
        placed: &[PlacedLandmark],
    ) -> Result<Self, SimError> {
        validate_config(config)?;
        let size = config.size_m;
        let mut world = World::new(kind, DVec2::ZERO, DVec2::splat(size), size * 0.5);
        let mut landmarks = Vec::with_capacity(placed.len());
        for (i, p) in placed.iter().enumerate() {
            let def = landmarks::find(&p.name).ok_or_else(|| {
                FieldError::new(
                    format!("landmarks[{i}].name"),
                    format!("unknown landmark {:?}", p.name),
                )
            })?;
            let pos = DVec2::from_array(p.position);
            if !pos.is_finite() || pos.x < 0.0 || pos.y < 0.0 || pos.x > size || pos.y > size {
                return Err(FieldError::new(
                    format!("landmarks[{i}].position"),
                    "must lie inside the arena",
                )
                .into());
            }
            let k = config.landmark_scale;
            let id = place_landmark(&mut world, def, pos, p.yaw, config.landmark_scale);
            let radius = world.objects[id as usize - 1].footprint_radius;
            landmarks.push(Landmark {
                object_id: id,
                def,
                position: pos,
                yaw: p.yaw,
                radius,
                height: def.height() * k,
            });
        }
        world.finish();
        Ok(Self {
            config: config.clone(),
            landmarks,
            world,
        })
    }

    /// The layout in serialisable form.
    pub fn placements(&self) -> Vec<PlacedLandmark> {
        self.landmarks
            .iter()
            .map(|l| PlacedLandmark {
                name: l.def.name.to_string(),
                position: l.position.to_array(),
                yaw: l.yaw,
            })
            .collect()
    }

    /// Smallest distance from ground point `p` to any landmark footprint edge, metres
    /// (negative inside a footprint), ignoring landmark `except` (an object id).
    pub fn footprint_clearance(&self, p: DVec2, except: Option<u32>) -> f64 {
        self.landmarks
            .iter()
            .filter(|l| Some(l.object_id) != except)
            .map(|l| (p - l.position).length() - l.radius)
            .fold(f64::INFINITY, f64::min)
    }

    /// Distance from `p` to the nearest arena wall, metres (negative outside).
    pub fn wall_clearance(&self, p: DVec2) -> f64 {
        let s = self.config.size_m;
        p.x.min(p.y).min(s - p.x).min(s - p.y)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::stream;

    #[test]
    fn layouts_respect_counts_spacing_and_bounds() {
        for (kind, config) in [
            (WorldKind::ArenaCage, ArenaConfig::cage()),
            (WorldKind::ArenaLarge, ArenaConfig::large()),
        ] {
            for seed in 0..40 {
                let mut rng = stream(seed, 1);
                let a = Arena::generate(kind, &config, &mut rng, seed).expect("layout");
                let n = a.landmarks.len();
                assert!((config.landmarks_min..=config.landmarks_max).contains(&n));
                for (i, l) in a.landmarks.iter().enumerate() {
                    assert!(a.wall_clearance(l.position) >= l.radius + config.min_gap_m - 1e-9);
                    let idx = CATALOGUE
                        .iter()
                        .position(|d| d.name == l.def.name)
                        .unwrap_or(usize::MAX);
                    assert!(idx < config.landmark_pool);
                    for m in &a.landmarks[i + 1..] {
                        assert_ne!(l.def.name, m.def.name);
                        let gap = (l.position - m.position).length() - l.radius - m.radius;
                        assert!(gap >= config.min_gap_m - 1e-9, "gap {gap}");
                    }
                }
            }
        }
    }

    #[test]
    fn same_seed_same_layout_and_placements_round_trip() {
        let c = ArenaConfig::cage();
        let a = Arena::generate(WorldKind::ArenaCage, &c, &mut stream(7, 1), 7).expect("layout");
        let b = Arena::generate(WorldKind::ArenaCage, &c, &mut stream(7, 1), 7).expect("layout");
        assert_eq!(a.placements(), b.placements());
        let c2 =
            Arena::from_placements(WorldKind::ArenaCage, &c, &a.placements()).expect("rebuild");
        assert_eq!(c2.placements(), a.placements());
        let bad = vec![PlacedLandmark {
            name: "unicorn".into(),
            position: [1.0, 1.0],
            yaw: 0.0,
        }];
        let err = Arena::from_placements(WorldKind::ArenaCage, &c, &bad)
            .err()
            .map(|e| e.to_string());
        assert!(err.is_some_and(|e| e.contains("landmarks[0].name")));
    }

    #[test]
    fn landmark_colliders_are_where_the_layout_says() {
        let c = ArenaConfig::cage();
        let a = Arena::generate(WorldKind::ArenaCage, &c, &mut stream(3, 1), 3).expect("layout");
        for l in &a.landmarks {
            // A downward ray above the base centre of most landmarks hits that landmark.
            let hit = a.world.cast_ray(
                DVec3::new(l.position.x, l.position.y, 3.0),
                DVec3::NEG_Z,
                5.0,
                false,
            );
            let id = hit.map(|h| h.object_id);
            assert!(
                id == Some(l.object_id) || l.def.name == "ladder" || l.def.name == "bench",
                "{}",
                l.def.name
            );
        }
    }
}
