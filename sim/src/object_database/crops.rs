//! Image crops for the object database: resizing to the crop size, cutting a box out of a
//! frame, and rendering a landmark's crops from first-person viewpoints around it.

use rand::RngExt;

use aviary_proto::WorldKind;

use crate::math::{DVec2, DVec3};
use crate::render::{Camera, Intrinsics, Randomisation, RenderError, Renderer, Scene};
use crate::rng::stream;
use crate::world::World;
use crate::world::arena::place_landmark;
use crate::world::landmarks::LandmarkDef;

use super::CROP_SIZE;

/// Resizes an image to [`CROP_SIZE`] square (bilinear; the aspect ratio is not kept, as
/// drif's crops are not).
pub fn resize_to_crop(img: &image::RgbImage) -> image::RgbImage {
    image::imageops::resize(
        img,
        CROP_SIZE,
        CROP_SIZE,
        image::imageops::FilterType::Triangle,
    )
}

/// Cuts box `[x0, y0, x1, y1]` (pixels, exclusive upper bounds) out of `img`, grown by
/// `margin` of its larger side on every side and made square about its centre (clamped to
/// the image), and resizes it to [`CROP_SIZE`]. `None` for an empty box.
pub fn crop_box(img: &image::RgbImage, bbox: [u32; 4], margin: f64) -> Option<image::RgbImage> {
    let [x0, y0, x1, y1] = bbox;
    if x1 <= x0 || y1 <= y0 || x0 >= img.width() || y0 >= img.height() {
        return None;
    }
    let side = f64::from((x1 - x0).max(y1 - y0)) * (1.0 + 2.0 * margin);
    let cx = 0.5 * f64::from(x0 + x1);
    let cy = 0.5 * f64::from(y0 + y1);
    let clamp = |v: f64, hi: u32| v.round().clamp(0.0, f64::from(hi)) as u32;
    let (ax, ay) = (
        clamp(cx - 0.5 * side, img.width()),
        clamp(cy - 0.5 * side, img.height()),
    );
    let (bx, by) = (
        clamp(cx + 0.5 * side, img.width()),
        clamp(cy + 0.5 * side, img.height()),
    );
    if bx <= ax || by <= ay {
        return None;
    }
    let view = image::imageops::crop_imm(img, ax, ay, bx - ax, by - ay).to_image();
    Some(resize_to_crop(&view))
}

/// Fewest pixels of the object a rendered view must show to make a crop.
const MIN_PIXELS: usize = 40;

/// Renders `n` crops of landmark `def` standing alone in an empty drone cage, seen from the
/// drone's camera height at 0.9-2.2 m (times `scale`) from bearings spread around it, each
/// view with its own lighting and ground randomisation drawn from `seed`. The crops are cut
/// around the object's exact mask, with a 10 % margin, so they show some ground as a
/// detector's boxes do.
pub fn render_crops(
    renderer: &mut Renderer,
    def: &LandmarkDef,
    scale: f64,
    n: usize,
    seed: u64,
) -> Result<Vec<image::RgbImage>, RenderError> {
    let kind = if scale > 2.0 {
        WorldKind::ArenaLarge
    } else {
        WorldKind::ArenaCage
    };
    let size = 4.7 * scale.max(1.0);
    let centre = DVec2::splat(0.5 * size);
    let mut world = World::new(kind, DVec2::ZERO, DVec2::splat(size), size);
    let id = place_landmark(&mut world, def, centre, 0.0, scale);
    world.finish();
    let intrinsics = Intrinsics::default();
    let mut rng = stream(seed, crate::rng::streams::RENDER + 11);
    let mut out = Vec::with_capacity(n);
    let mut attempts = 0;
    while out.len() < n && attempts < 20 * n.max(1) {
        attempts += 1;
        let bearing = std::f64::consts::TAU * (out.len() as f64 + rng.random_range(0.0..1.0))
            / n.max(1) as f64;
        let dist = rng.random_range(0.9..2.2) * scale;
        let height = rng.random_range(0.5..0.9) * scale;
        let eye = DVec3::new(
            centre.x + dist * bearing.cos(),
            centre.y + dist * bearing.sin(),
            height,
        );
        let target_z = 0.5 * def.height() * scale;
        let yaw = (centre.y - eye.y).atan2(centre.x - eye.x) + rng.random_range(-0.25..0.25);
        let pitch = ((height - target_z) / dist).atan();
        let scene = Scene::new(&world, rng.random(), &Randomisation::default());
        let frame = renderer.render_one(&scene, Camera::looking(intrinsics, eye, yaw, pitch))?;
        let (mut x0, mut y0, mut x1, mut y1, mut pixels) = (u32::MAX, u32::MAX, 0, 0, 0usize);
        for y in 0..frame.height {
            for x in 0..frame.width {
                if frame.ids[frame.index(x, y)] == id {
                    x0 = x0.min(x);
                    y0 = y0.min(y);
                    x1 = x1.max(x + 1);
                    y1 = y1.max(y + 1);
                    pixels += 1;
                }
            }
        }
        if pixels < MIN_PIXELS {
            continue;
        }
        if let Some(c) = crop_box(&frame.rgb_image(), [x0, y0, x1, y1], 0.1) {
            out.push(c);
        }
    }
    if out.len() < n {
        return Err(RenderError::Image(format!(
            "{}: only {} of {n} views showed it",
            def.name,
            out.len()
        )));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn boxes_are_squared_grown_and_clamped() {
        // A 20 x 10 box in a 64 x 48 image: grown to 24 square about its centre.
        let img = image::RgbImage::from_fn(64, 48, |x, y| image::Rgb([x as u8, y as u8, 0]));
        let c = crop_box(&img, [20, 20, 40, 30], 0.1).expect("crop");
        assert_eq!(c.dimensions(), (CROP_SIZE, CROP_SIZE));
        // Left edge at x = 30 - 12 = 18, top at y = 25 - 12 = 13: the top-left crop pixel
        // comes from there (bilinear: within a pixel).
        let p = c.get_pixel(0, 0).0;
        assert!((17..=19).contains(&p[0]), "{p:?}");
        assert!((12..=14).contains(&p[1]), "{p:?}");
        // Clamped at the image edge rather than reading outside it.
        assert!(crop_box(&img, [0, 0, 64, 48], 0.5).is_some());
        assert!(crop_box(&img, [5, 5, 5, 9], 0.1).is_none());
        assert!(crop_box(&img, [70, 5, 80, 9], 0.1).is_none());
    }
}
