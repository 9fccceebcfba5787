//! A world prepared for drawing: one instance of a unit mesh per collider part, with seeded
//! domain randomisation of colours, lighting and texture noise.

use bytemuck::{Pod, Zeroable};
use rand::RngExt;
use serde::{Deserialize, Serialize};

use crate::math::DVec3;
use crate::rng::{SimRng, stream, streams};
use crate::world::{ObjectClass, Primitive, World};

/// Surface kinds the shader textures differently.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum Material {
    /// Uniform colour.
    Plain = 0,
    /// Grass-like ground noise.
    Ground = 1,
    /// Leafy noise.
    Leaves = 2,
    /// Vertical bark streaks.
    Bark = 3,
    /// Faint skin noise.
    Fruit = 4,
}

/// Per-instance data as the shader reads it (48 bytes).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct GpuInstance {
    /// Centre, world frame, metres.
    pub translation: [f32; 3],
    /// Rotation about z, radians.
    pub yaw: f32,
    /// Scale of the unit mesh along its axes, metres.
    pub scale: [f32; 3],
    /// [`Material`].
    pub material: u32,
    /// RGB albedo (display values), 0..1.
    pub colour: [f32; 3],
    /// Object id written to the instance mask.
    pub object_id: u32,
}

/// Which unit mesh an instance uses (spheres pick a level of detail per view).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Shape {
    /// Cube mesh.
    Cube,
    /// Cylinder mesh.
    Cylinder,
    /// Cone mesh.
    Cone,
    /// A sphere (ray-traced on a camera-facing quad).
    Sphere,
}

/// One drawable part.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneInstance {
    /// Mesh family.
    pub shape: Shape,
    /// GPU data.
    pub gpu: GpuInstance,
    /// Bounding-sphere centre, metres.
    pub centre: DVec3,
    /// Bounding-sphere radius, metres.
    pub radius: f64,
}

/// Lighting and texture parameters of a scene.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Lighting {
    /// Unit direction towards the sun, world frame.
    pub sun_direction: [f32; 3],
    /// Diffuse (Lambert) intensity.
    pub sun_intensity: f32,
    /// Ambient intensity.
    pub ambient: f32,
    /// Amplitude of the procedural texture noise (0 = none).
    pub noise_amplitude: f32,
    /// Offset of the noise field, metres (so textures differ between seeds).
    pub noise_offset: [f32; 3],
    /// Sky colour (the background of every pixel no surface covers).
    pub sky: [f32; 3],
}

impl Default for Lighting {
    fn default() -> Self {
        let d = DVec3::new(0.4, 0.3, 0.85).normalize();
        Self {
            sun_direction: [d.x as f32, d.y as f32, d.z as f32],
            sun_intensity: 0.7,
            ambient: 0.4,
            noise_amplitude: 0.25,
            noise_offset: [0.0; 3],
            sky: [0.55, 0.7, 0.92],
        }
    }
}

impl Lighting {
    /// Unlit, untextured: every pixel shows its albedo exactly (for labels and tests).
    pub fn flat() -> Self {
        Self {
            sun_intensity: 0.0,
            ambient: 1.0,
            noise_amplitude: 0.0,
            ..Self::default()
        }
    }
}

/// How much randomisation a seed applies.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
#[schema(default)]
pub struct Randomisation {
    /// Apply any randomisation at all.
    pub enabled: bool,
    /// Relative per-channel colour jitter per object (0.1 = +-10%).
    pub colour_jitter: f32,
    /// Range of the sun's elevation, radians.
    #[schema(value_type = Vec<f32>, min_items = 2, max_items = 2)]
    pub sun_elevation_rad: [f32; 2],
    /// Range of the sun's intensity.
    #[schema(value_type = Vec<f32>, min_items = 2, max_items = 2)]
    pub sun_intensity: [f32; 2],
    /// Range of the ambient intensity.
    #[schema(value_type = Vec<f32>, min_items = 2, max_items = 2)]
    pub ambient: [f32; 2],
    /// Range of the texture noise amplitude.
    #[schema(value_type = Vec<f32>, min_items = 2, max_items = 2)]
    pub noise_amplitude: [f32; 2],
}

impl Default for Randomisation {
    fn default() -> Self {
        Self {
            enabled: true,
            colour_jitter: 0.08,
            sun_elevation_rad: [0.6, 1.3],
            sun_intensity: [0.55, 0.85],
            ambient: [0.3, 0.5],
            noise_amplitude: [0.15, 0.35],
        }
    }
}

impl Randomisation {
    /// No randomisation: the world's own colours and the default lighting.
    pub fn none() -> Self {
        Self {
            enabled: false,
            ..Self::default()
        }
    }
}

/// A world ready to draw.
#[derive(Debug, Clone)]
pub struct Scene {
    /// Drawable parts.
    pub instances: Vec<SceneInstance>,
    /// Lighting of every view of this scene.
    pub lighting: Lighting,
    /// Class of each object id (index = id; 0 = sky).
    pub classes: Vec<Option<ObjectClass>>,
}

fn material_of(class: ObjectClass) -> Material {
    match class {
        ObjectClass::Ground => Material::Ground,
        ObjectClass::Leaves | ObjectClass::Canopy => Material::Leaves,
        ObjectClass::Trunk => Material::Bark,
        ObjectClass::Fruit => Material::Fruit,
        ObjectClass::Landmark => Material::Plain,
    }
}

fn range(rng: &mut SimRng, r: [f32; 2]) -> f32 {
    if r[1] > r[0] {
        rng.random_range(r[0]..r[1])
    } else {
        r[0]
    }
}

impl Scene {
    /// Builds the scene of `world`, randomised from `seed` (the episode seed: the render
    /// stream is independent of the layout and task streams).
    pub fn new(world: &World, seed: u64, rand: &Randomisation) -> Self {
        let mut rng = stream(seed, streams::RENDER);
        let lighting = if rand.enabled {
            let az = rng.random_range(0.0..std::f32::consts::TAU);
            let el = range(&mut rng, rand.sun_elevation_rad);
            Lighting {
                sun_direction: [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()],
                sun_intensity: range(&mut rng, rand.sun_intensity),
                ambient: range(&mut rng, rand.ambient),
                noise_amplitude: range(&mut rng, rand.noise_amplitude),
                noise_offset: [
                    rng.random_range(0.0..100.0),
                    rng.random_range(0.0..100.0),
                    rng.random_range(0.0..100.0),
                ],
                ..Lighting::default()
            }
        } else {
            Lighting::default()
        };
        Self::with_lighting(
            world,
            lighting,
            if rand.enabled {
                rand.colour_jitter
            } else {
                0.0
            },
            &mut rng,
        )
    }

    /// Builds the scene with explicit lighting and per-object colour jitter.
    pub fn with_lighting(
        world: &World,
        lighting: Lighting,
        colour_jitter: f32,
        rng: &mut SimRng,
    ) -> Self {
        let mut instances = Vec::new();
        let mut classes = vec![None; world.objects.len() + 1];
        for o in &world.objects {
            classes[o.id as usize] = Some(o.class);
            let jitter: [f32; 3] = if colour_jitter > 0.0 {
                [0, 1, 2].map(|_| 1.0 + rng.random_range(-colour_jitter..colour_jitter))
            } else {
                [1.0; 3]
            };
            let material = material_of(o.class) as u32;
            for part in &o.parts {
                let (shape, scale, radius) = match part.primitive {
                    Primitive::Cuboid { half_extents: h } => (
                        Shape::Cube,
                        h,
                        (h[0] * h[0] + h[1] * h[1] + h[2] * h[2]).sqrt(),
                    ),
                    Primitive::Cylinder {
                        radius,
                        half_height,
                    } => (
                        Shape::Cylinder,
                        [radius, radius, half_height],
                        (radius * radius + half_height * half_height).sqrt(),
                    ),
                    Primitive::Cone {
                        radius,
                        half_height,
                    } => (
                        Shape::Cone,
                        [radius, radius, half_height],
                        (radius * radius + half_height * half_height).sqrt(),
                    ),
                    Primitive::Sphere { radius } => (Shape::Sphere, [radius; 3], radius),
                };
                let c = part.colour;
                instances.push(SceneInstance {
                    shape,
                    gpu: GpuInstance {
                        translation: part.position.to_array().map(|v| v as f32),
                        yaw: part.yaw as f32,
                        scale: scale.map(|v| v as f32),
                        material,
                        colour: [
                            (c[0] * jitter[0]).clamp(0.0, 1.0),
                            (c[1] * jitter[1]).clamp(0.0, 1.0),
                            (c[2] * jitter[2]).clamp(0.0, 1.0),
                        ],
                        object_id: o.id,
                    },
                    centre: part.position,
                    radius,
                });
            }
        }
        Self {
            instances,
            lighting,
            classes,
        }
    }

    /// The class of object `id` (`None` for 0, the sky, or an unknown id).
    pub fn class_of(&self, id: u32) -> Option<ObjectClass> {
        self.classes.get(id as usize).copied().flatten()
    }
}
