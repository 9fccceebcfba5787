//! Rendered frames and their image files.

use std::path::Path;

use crate::world::ObjectClass;

use super::RenderError;
use super::scene::Scene;

/// One rendered view.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// RGB8, row-major from the top-left pixel.
    pub rgb: Vec<u8>,
    /// Object id per pixel (0 = sky).
    pub ids: Vec<u32>,
    /// Planar depth per pixel, metres along the optical axis (0 = sky, no surface).
    pub depth: Vec<f32>,
}

/// Display colours of the classes in colourised masks.
pub fn class_colour(class: Option<ObjectClass>) -> [u8; 3] {
    match class {
        None => [0, 0, 0],
        Some(ObjectClass::Ground) => [90, 70, 40],
        Some(ObjectClass::Landmark) => [60, 120, 255],
        Some(ObjectClass::Trunk) => [160, 80, 20],
        Some(ObjectClass::Canopy) => [20, 110, 20],
        Some(ObjectClass::Leaves) => [60, 200, 60],
        Some(ObjectClass::Fruit) => [255, 140, 0],
    }
}

fn save(path: &Path, result: image::ImageResult<()>) -> Result<(), RenderError> {
    result.map_err(|e| RenderError::Image(format!("{}: {e}", path.display())))
}

impl Frame {
    /// Pixel index of `(x, y)`.
    pub fn index(&self, x: u32, y: u32) -> usize {
        (y * self.width + x) as usize
    }

    /// The RGB image.
    pub fn rgb_image(&self) -> image::RgbImage {
        image::RgbImage::from_raw(self.width, self.height, self.rgb.clone()).unwrap_or_default()
    }

    /// Writes the RGB image as PNG.
    pub fn save_rgb(&self, path: &Path) -> Result<(), RenderError> {
        save(path, self.rgb_image().save(path))
    }

    /// Writes the instance mask as a 16-bit grayscale PNG of object ids (0 = sky).
    pub fn save_ids(&self, path: &Path) -> Result<(), RenderError> {
        let data: Vec<u16> = self
            .ids
            .iter()
            .map(|&i| i.min(u16::MAX as u32) as u16)
            .collect();
        let img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(
            self.width,
            self.height,
            data,
        )
        .unwrap_or_default();
        save(path, img.save(path))
    }

    /// Writes depth as a 16-bit grayscale PNG in millimetres (0 = no surface; clamped at
    /// 65.535 m).
    pub fn save_depth_mm(&self, path: &Path) -> Result<(), RenderError> {
        let data: Vec<u16> = self
            .depth
            .iter()
            .map(|&d| (d * 1000.0).round().clamp(0.0, 65535.0) as u16)
            .collect();
        let img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(
            self.width,
            self.height,
            data,
        )
        .unwrap_or_default();
        save(path, img.save(path))
    }

    /// The mask coloured by class, for looking at.
    pub fn class_image(&self, scene: &Scene) -> image::RgbImage {
        let mut img = image::RgbImage::new(self.width, self.height);
        for (p, id) in img.pixels_mut().zip(&self.ids) {
            *p = image::Rgb(class_colour(scene.class_of(*id)));
        }
        img
    }

    /// Pixels showing object `id`.
    pub fn pixels_of(&self, id: u32) -> usize {
        self.ids.iter().filter(|&&i| i == id).count()
    }

    /// Centroid (pixel coordinates, centres at +0.5) of the pixels showing `id`.
    pub fn centroid_of(&self, id: u32) -> Option<(f64, f64)> {
        let (mut n, mut sx, mut sy) = (0usize, 0.0, 0.0);
        for y in 0..self.height {
            for x in 0..self.width {
                if self.ids[self.index(x, y)] == id {
                    n += 1;
                    sx += x as f64 + 0.5;
                    sy += y as f64 + 0.5;
                }
            }
        }
        (n > 0).then(|| (sx / n as f64, sy / n as f64))
    }
}
