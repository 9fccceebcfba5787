//! Augmented-reality training data (few-shot grounding, REFERENCE.md A): landmark objects
//! rendered into first-person frames of empty worlds, or over user-supplied photos, with exact
//! masks and boxes and brightness/contrast jitter.
//!
//! Every sample is a pure function of its record: the object layer is re-rendered from the
//! recorded camera and placements, so a dataset can be checked (or regenerated) exactly.

use std::path::{Path, PathBuf};

use rand::RngExt;
use serde::{Deserialize, Serialize};

use aviary_proto::WorldKind;
use aviary_proto::world::{ArenaConfig, LandmarkSet};

use crate::math::{DVec2, DVec3};
use crate::rng::stream;
use crate::world::World;
use crate::world::arena::place_landmark;
use crate::world::landmarks;

use super::{Camera, Frame, Intrinsics, Randomisation, RenderError, Renderer, Scene};

/// Where a sample's background comes from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Background {
    /// A frame rendered in an empty world (ground and sky only) from the sample's camera,
    /// with the scene randomised by `seed`.
    Rendered {
        /// Seed of the background scene's randomisation.
        seed: u64,
    },
    /// A user-supplied image, resized to the sample's size.
    File {
        /// Path of the PNG or JPEG.
        path: PathBuf,
    },
}

/// A landmark in a sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ArObject {
    /// Value of its pixels in the mask (1, 2, ...).
    pub index: u8,
    /// Catalogue name.
    pub name: String,
    /// Its referring phrases.
    pub phrases: Vec<String>,
    /// Base centre on the ground plane, world frame, metres.
    pub position: [f64; 2],
    /// Rotation about z, radians.
    pub yaw: f64,
    /// Bounding box of its visible pixels, `[x0, y0, x1, y1]` (exclusive upper bounds).
    pub bbox: [u32; 4],
    /// Visible pixels.
    pub pixels: u32,
}

/// The camera of a sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ArCamera {
    /// Optical centre, world frame, metres.
    pub position: [f64; 3],
    /// Heading, radians.
    pub yaw: f64,
    /// Downward tilt, radians.
    pub pitch: f64,
}

/// One sample's record in the dataset index.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ArRecord {
    /// Image file, relative to the dataset directory.
    pub image: String,
    /// Mask file (8-bit PNG: 0 background, k = object with index k).
    pub mask: String,
    /// Background file (the background before compositing and jitter), relative.
    pub background_image: String,
    /// The sample's seed.
    pub seed: u64,
    /// Camera.
    pub camera: ArCamera,
    /// Image size and field of view.
    pub intrinsics: Intrinsics,
    /// Background source.
    pub background: Background,
    /// Seed of the object layer's lighting randomisation.
    pub object_seed: u64,
    /// Landmark scale (1 = cage size).
    pub scale: f64,
    /// Objects, front to back as placed.
    pub objects: Vec<ArObject>,
    /// Added to every channel after compositing, in 0..255 units.
    pub brightness: f32,
    /// Contrast factor about mid-grey applied after compositing.
    pub contrast: f32,
}

/// The dataset index (`index.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct ArIndex {
    /// World family the samples are drawn in.
    pub world: Option<WorldKind>,
    /// Samples.
    pub samples: Vec<ArRecord>,
}

/// Generation settings.
#[derive(Debug, Clone, PartialEq)]
pub struct ArConfig {
    /// World family (sets the arena size, landmark pool and scale).
    pub world: WorldKind,
    /// Which objects are composited (with the world family's catalogue prefix).
    pub landmark_set: LandmarkSet,
    /// Image size and field of view.
    pub intrinsics: Intrinsics,
    /// Fewest and most objects per image.
    pub objects: (usize, usize),
    /// Range of object distances from the camera, in cage metres (times the scale).
    pub distance: (f64, f64),
    /// Brightness jitter range, 0..255 units.
    pub brightness: f32,
    /// Contrast jitter range (factor `1 +- contrast`).
    pub contrast: f32,
    /// User background images; when empty, backgrounds are rendered.
    pub backgrounds: Vec<PathBuf>,
}

impl Default for ArConfig {
    fn default() -> Self {
        Self {
            world: WorldKind::ArenaCage,
            landmark_set: LandmarkSet::Catalogue,
            intrinsics: Intrinsics::default(),
            objects: (1, 3),
            distance: (0.7, 3.0),
            brightness: 25.0,
            contrast: 0.2,
            backgrounds: Vec::new(),
        }
    }
}

/// A generated sample.
#[derive(Debug, Clone)]
pub struct ArSample {
    /// Its record (file names left empty until written).
    pub record: ArRecord,
    /// The composite after jitter.
    pub image: image::RgbImage,
    /// The mask (object index per pixel).
    pub mask: image::GrayImage,
    /// The background before compositing.
    pub background: image::RgbImage,
}

fn arena_config(kind: WorldKind) -> ArenaConfig {
    if kind == WorldKind::ArenaLarge {
        ArenaConfig::large()
    } else {
        ArenaConfig::cage()
    }
}

fn camera_of(rec: &ArRecord) -> Camera {
    Camera::looking(
        rec.intrinsics,
        DVec3::from_array(rec.camera.position),
        rec.camera.yaw,
        rec.camera.pitch,
    )
}

/// Renders the object layer of a record: its landmarks alone (no ground), from its camera.
pub fn render_objects(
    renderer: &mut Renderer,
    rec: &ArRecord,
    world_kind: WorldKind,
) -> Result<Frame, RenderError> {
    let size = arena_config(world_kind).size_m;
    let mut world = World::without_ground(world_kind, DVec2::ZERO, DVec2::splat(size));
    for o in &rec.objects {
        if let Some(def) = landmarks::find(&o.name) {
            place_landmark(
                &mut world,
                def,
                DVec2::from_array(o.position),
                o.yaw,
                rec.scale,
            );
        }
    }
    world.finish();
    let scene = Scene::new(&world, rec.object_seed, &Randomisation::default());
    renderer.render_one(&scene, camera_of(rec))
}

/// Renders or loads a record's background.
pub fn background_of(
    renderer: &mut Renderer,
    rec: &ArRecord,
    world_kind: WorldKind,
) -> Result<image::RgbImage, RenderError> {
    match &rec.background {
        Background::Rendered { seed } => {
            let size = arena_config(world_kind).size_m;
            let mut world = World::new(world_kind, DVec2::ZERO, DVec2::splat(size), size);
            world.finish();
            let scene = Scene::new(&world, *seed, &Randomisation::default());
            Ok(renderer.render_one(&scene, camera_of(rec))?.rgb_image())
        }
        Background::File { path } => load_background(path, rec.intrinsics),
    }
}

/// Loads a PNG or JPEG and resizes it to the image size.
pub fn load_background(
    path: &Path,
    intrinsics: Intrinsics,
) -> Result<image::RgbImage, RenderError> {
    let img =
        image::open(path).map_err(|e| RenderError::Image(format!("{}: {e}", path.display())))?;
    Ok(image::imageops::resize(
        &img.to_rgb8(),
        intrinsics.width,
        intrinsics.height,
        image::imageops::FilterType::Triangle,
    ))
}

/// Composites an object layer over a background and applies the jitter. Returns the image
/// and the mask (`index_of[object id]` per covered pixel).
pub fn composite(
    background: &image::RgbImage,
    layer: &Frame,
    index_of: &dyn Fn(u32) -> u8,
    brightness: f32,
    contrast: f32,
) -> (image::RgbImage, image::GrayImage) {
    let (w, h) = (layer.width, layer.height);
    let mut out = image::RgbImage::new(w, h);
    let mut mask = image::GrayImage::new(w, h);
    for y in 0..h {
        for x in 0..w {
            let i = layer.index(x, y);
            let id = layer.ids[i];
            let src = if id != 0 {
                mask.put_pixel(x, y, image::Luma([index_of(id)]));
                [layer.rgb[3 * i], layer.rgb[3 * i + 1], layer.rgb[3 * i + 2]]
            } else {
                background.get_pixel(x, y).0
            };
            let px = src.map(|c| {
                ((c as f32 - 128.0) * contrast + 128.0 + brightness)
                    .round()
                    .clamp(0.0, 255.0) as u8
            });
            out.put_pixel(x, y, image::Rgb(px));
        }
    }
    (out, mask)
}

fn fill_boxes(rec: &mut ArRecord, mask: &image::GrayImage) {
    for o in &mut rec.objects {
        let (mut x0, mut y0, mut x1, mut y1, mut n) = (u32::MAX, u32::MAX, 0, 0, 0);
        for (x, y, p) in mask.enumerate_pixels() {
            if p.0[0] == o.index {
                x0 = x0.min(x);
                y0 = y0.min(y);
                x1 = x1.max(x + 1);
                y1 = y1.max(y + 1);
                n += 1;
            }
        }
        o.bbox = if n > 0 { [x0, y0, x1, y1] } else { [0; 4] };
        o.pixels = n;
    }
}

/// Generates sample `seed`.
pub fn generate(
    renderer: &mut Renderer,
    config: &ArConfig,
    seed: u64,
) -> Result<ArSample, RenderError> {
    let arena = arena_config(config.world);
    let k = arena.landmark_scale;
    let mut rng = stream(seed, crate::rng::streams::RENDER + 10);
    let size = arena.size_m;
    let h = arena.flight_height_m * rng.random_range(0.85..1.15);
    let cam = ArCamera {
        position: [
            rng.random_range(0.1 * size..0.9 * size),
            rng.random_range(0.1 * size..0.9 * size),
            h,
        ],
        yaw: rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
        pitch: rng.random_range(0.05..0.35),
    };
    let pool = landmarks::pool(config.landmark_set, arena.landmark_pool);
    let n = rng.random_range(config.objects.0..=config.objects.1.max(config.objects.0));
    let half_fov = 0.5 * config.intrinsics.hfov_rad * 0.8;
    let mut objects: Vec<ArObject> = Vec::new();
    let mut tries = 0;
    while objects.len() < n && tries < 200 {
        tries += 1;
        let def = pool[rng.random_range(0..pool.len())];
        if objects.iter().any(|o| o.name == def.name) {
            continue;
        }
        let dist = rng.random_range(config.distance.0..config.distance.1) * k;
        let bearing = cam.yaw + rng.random_range(-half_fov..half_fov);
        let p = DVec2::new(
            cam.position[0] + dist * bearing.cos(),
            cam.position[1] + dist * bearing.sin(),
        );
        let r = def.footprint_radius() * k;
        let clear = objects.iter().all(|o| {
            let other = landmarks::find(&o.name).map_or(0.0, |d| d.footprint_radius() * k);
            (DVec2::from_array(o.position) - p).length() > r + other + 0.05 * k
        });
        if !clear {
            continue;
        }
        objects.push(ArObject {
            index: objects.len() as u8 + 1,
            name: def.name.to_string(),
            phrases: def.phrases.iter().map(|s| s.to_string()).collect(),
            position: p.to_array(),
            yaw: rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
            bbox: [0; 4],
            pixels: 0,
        });
    }
    let background = if config.backgrounds.is_empty() {
        Background::Rendered { seed: rng.random() }
    } else {
        Background::File {
            path: config.backgrounds[rng.random_range(0..config.backgrounds.len())].clone(),
        }
    };
    let mut record = ArRecord {
        image: String::new(),
        mask: String::new(),
        background_image: String::new(),
        seed,
        camera: cam,
        intrinsics: config.intrinsics,
        background,
        object_seed: rng.random(),
        scale: k,
        objects,
        brightness: rng.random_range(-config.brightness..=config.brightness),
        contrast: 1.0 + rng.random_range(-config.contrast..=config.contrast),
    };
    let (image, mask, background) = compose(renderer, &record, config.world)?;
    fill_boxes(&mut record, &mask);
    Ok(ArSample {
        record,
        image,
        mask,
        background,
    })
}

/// Re-creates a record's composite, mask and background from the record alone.
pub fn compose(
    renderer: &mut Renderer,
    rec: &ArRecord,
    world_kind: WorldKind,
) -> Result<(image::RgbImage, image::GrayImage, image::RgbImage), RenderError> {
    let layer = render_objects(renderer, rec, world_kind)?;
    let background = background_of(renderer, rec, world_kind)?;
    // Object ids follow placement order (objects are the world's only objects).
    let index_of = |id: u32| id.min(255) as u8;
    let (image, mask) = composite(&background, &layer, &index_of, rec.brightness, rec.contrast);
    Ok((image, mask, background))
}

/// Writes `n` samples (seeds `seed..seed + n`) to `dir`: `images/`, `masks/`,
/// `backgrounds/` and `index.json`.
pub fn write_dataset(
    renderer: &mut Renderer,
    config: &ArConfig,
    dir: &Path,
    n: u64,
    seed: u64,
) -> Result<ArIndex, RenderError> {
    let io = |e: std::io::Error| RenderError::Image(format!("{}: {e}", dir.display()));
    for sub in ["images", "masks", "backgrounds"] {
        std::fs::create_dir_all(dir.join(sub)).map_err(io)?;
    }
    let mut index = ArIndex {
        world: Some(config.world),
        samples: Vec::new(),
    };
    for i in 0..n {
        let mut s = generate(renderer, config, seed + i)?;
        let stem = format!("{:06}", i);
        s.record.image = format!("images/{stem}.png");
        s.record.mask = format!("masks/{stem}.png");
        s.record.background_image = format!("backgrounds/{stem}.png");
        let save = |img: &dyn Fn(&Path) -> image::ImageResult<()>, rel: &str| {
            img(&dir.join(rel)).map_err(|e| RenderError::Image(format!("{rel}: {e}")))
        };
        save(&|p| s.image.save(p), &s.record.image)?;
        save(&|p| s.mask.save(p), &s.record.mask)?;
        save(&|p| s.background.save(p), &s.record.background_image)?;
        index.samples.push(s.record);
    }
    let json =
        serde_json::to_string_pretty(&index).map_err(|e| RenderError::Image(e.to_string()))?;
    let tmp = dir.join(".index.json.tmp");
    std::fs::write(&tmp, json).map_err(io)?;
    std::fs::rename(&tmp, dir.join("index.json")).map_err(io)?;
    Ok(index)
}
