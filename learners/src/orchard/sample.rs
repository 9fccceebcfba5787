//! One training sample of the orchard student: a downsampled first-person frame, its fruit
//! mask and the teacher's three waypoint labels, plus the conversions to network inputs and
//! the thesis's mirror augmentation.

use aviary_proto::PoseIncrement;
use aviary_sim::render::Frame;

use crate::bins::{AXES, WAYPOINTS};
use crate::segmenter::{MaskedImage, mirror_pixels};
use crate::tensors::ImageSize;

/// Waypoint labels: `[waypoint][axis]` in the thesis's order (x, y, z, yaw, pitch, roll),
/// metres and radians in the drone's heading frame (x forward, y left, z up).
pub type Waypoints = [[f32; AXES]; WAYPOINTS];

/// One sample. Images are row-major, top row first, at the rendered resolution (the
/// segmenter's; the student sees them pooled).
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// RGB8, `height * width * 3` bytes.
    pub rgb: Vec<u8>,
    /// Fruit mask, `height * width` bytes, 1 where a fruit pixel is (ground truth).
    pub mask: Vec<u8>,
    /// The teacher's labels.
    pub waypoints: Waypoints,
    /// Whether the teacher had seen the fruit when labelling (search vs approach).
    pub seen: bool,
    /// Seed of the episode the sample comes from.
    pub seed: u64,
}

impl MaskedImage for Sample {
    fn rgb(&self) -> &[u8] {
        &self.rgb
    }
    fn mask(&self) -> &[u8] {
        &self.mask
    }
}

/// The RGB and fruit mask (1 where the fruit is, from the renderer's instance ids) of a
/// rendered frame, at its own size.
pub fn frame_sample(frame: &Frame, fruit_id: Option<u32>) -> (Vec<u8>, Vec<u8>) {
    let mask = frame
        .ids
        .iter()
        .map(|&id| u8::from(fruit_id == Some(id)))
        .collect();
    (frame.rgb.clone(), mask)
}

/// Box-downsamples an image of `size` by `factor`: RGB by the mean, the mask by "any fruit
/// pixel in the box", so a distant fruit of one rendered pixel survives.
pub fn pool(rgb: &[u8], mask: &[u8], size: ImageSize, factor: usize) -> (Vec<u8>, Vec<u8>) {
    let f = factor.max(1);
    let (w, h) = (size.width / f, size.height / f);
    let mut out_rgb = vec![0u8; w * h * 3];
    let mut out_mask = vec![0u8; w * h];
    for y in 0..h {
        for x in 0..w {
            let mut acc = [0u32; 3];
            let mut hit = 0u8;
            for dy in 0..f {
                for dx in 0..f {
                    let i = (y * f + dy) * size.width + x * f + dx;
                    for (c, a) in acc.iter_mut().enumerate() {
                        *a += u32::from(rgb[3 * i + c]);
                    }
                    hit |= u8::from(mask[i] != 0);
                }
            }
            let n = (f * f) as u32;
            for (c, a) in acc.iter().enumerate() {
                out_rgb[3 * (y * w + x) + c] = ((a + n / 2) / n) as u8;
            }
            out_mask[y * w + x] = hit;
        }
    }
    (out_rgb, out_mask)
}

/// Labels from three pose increments.
pub fn waypoints_of(increments: &[PoseIncrement]) -> Option<Waypoints> {
    if increments.len() != WAYPOINTS {
        return None;
    }
    let mut out = [[0.0f32; AXES]; WAYPOINTS];
    for (o, inc) in out.iter_mut().zip(increments) {
        for (v, x) in o.iter_mut().zip(inc.to_array()) {
            *v = x as f32;
        }
    }
    Some(out)
}

/// Pose increments from labels.
pub fn increments_of(w: &Waypoints) -> [PoseIncrement; WAYPOINTS] {
    w.map(|a| PoseIncrement::from_array(a.map(f64::from)))
}

/// The mirror image of a sample about the drone's local x-z plane: the image flipped left to
/// right, and every waypoint's lateral offset, yaw and roll negated.
pub fn mirrored(s: &Sample, size: ImageSize) -> Sample {
    let (rgb, mask) = mirror_pixels(&s.rgb, &s.mask, size);
    let mut waypoints = s.waypoints;
    for wp in &mut waypoints {
        wp[1] = -wp[1];
        wp[3] = -wp[3];
        wp[5] = -wp[5];
    }
    Sample {
        rgb,
        mask,
        waypoints,
        seen: s.seen,
        seed: s.seed,
    }
}

/// The distance between two waypoint sets used by DAgger (REFERENCE.md B): the sum over the
/// waypoints of the Euclidean position error (metres) plus the forward-axis mismatch, the
/// length of the difference of the two unit forward vectors (about the angle in radians).
pub fn waypoint_distance(a: &Waypoints, b: &Waypoints) -> f64 {
    let forward = |w: &[f32; AXES]| {
        let (yaw, pitch) = (f64::from(w[3]), f64::from(w[4]));
        [
            yaw.cos() * pitch.cos(),
            yaw.sin() * pitch.cos(),
            -pitch.sin(),
        ]
    };
    a.iter()
        .zip(b)
        .map(|(p, q)| {
            let dp: f64 = (0..3)
                .map(|k| (f64::from(p[k]) - f64::from(q[k])).powi(2))
                .sum::<f64>()
                .sqrt();
            let (fp, fq) = (forward(p), forward(q));
            let df: f64 = (0..3).map(|k| (fp[k] - fq[k]).powi(2)).sum::<f64>().sqrt();
            dp + df
        })
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Sample {
        let size = ImageSize {
            width: 4,
            height: 2,
        };
        Sample {
            rgb: (0..size.pixels() * 3).map(|i| i as u8).collect(),
            mask: vec![1, 0, 0, 0, 0, 0, 1, 1],
            waypoints: [[0.5, 0.2, 0.1, 0.3, 0.05, 0.02]; WAYPOINTS],
            seen: true,
            seed: 3,
        }
    }

    #[test]
    fn mirroring_flips_columns_and_lateral_axes_and_is_an_involution() {
        let size = ImageSize {
            width: 4,
            height: 2,
        };
        let s = sample();
        let m = mirrored(&s, size);
        assert_eq!(m.mask, vec![0, 0, 0, 1, 1, 1, 0, 0]);
        assert_eq!(&m.rgb[0..3], &s.rgb[9..12]);
        assert_eq!(m.waypoints[0], [0.5, -0.2, 0.1, -0.3, 0.05, -0.02]);
        assert_eq!(mirrored(&m, size), s);
    }

    #[test]
    fn pooling_averages_colour_and_keeps_any_fruit_pixel() {
        let size = ImageSize {
            width: 4,
            height: 2,
        };
        let rgb: Vec<u8> = (0..8).flat_map(|i| [i * 10, 0, 255]).collect();
        let mask = vec![0, 0, 0, 1, 0, 0, 0, 0];
        let (r, m) = pool(&rgb, &mask, size, 2);
        assert_eq!(m, vec![0, 1]);
        // Pixels 0, 1, 4, 5 -> mean of 0, 10, 40, 50 = 25.
        assert_eq!(&r[0..3], &[25, 0, 255]);
    }

    #[test]
    fn waypoint_distance_adds_position_and_heading_errors() {
        let a = [[0.0; AXES]; WAYPOINTS];
        let mut b = a;
        b[0][0] = 0.03;
        b[1][1] = 0.04;
        assert!((waypoint_distance(&a, &b) - 0.07).abs() < 1e-6);
        let mut c = a;
        c[2][3] = std::f32::consts::FRAC_PI_2;
        // Forward axes at right angles: sqrt(2) apart.
        assert!((waypoint_distance(&a, &c) - 2f64.sqrt()).abs() < 1e-6);
    }
}
