//! Batches of orchard samples as the student's inputs and targets.

use burn::tensor::{Device, Int, Tensor, TensorData};

use crate::bins::{AXES, BinRanges, WAYPOINTS};

use super::sample::{Waypoints, pool};
use crate::tensors::{ImageSize, rgb_planes};

/// The student's `[b, 4, h / factor, w / factor]` input from images of `size`: pooled RGB
/// planes then the pooled mask plane.
pub fn student_batch(
    images: &[&[u8]],
    masks: &[&[u8]],
    size: ImageSize,
    factor: usize,
    device: &Device,
) -> Tensor<4> {
    let f = factor.max(1);
    let small = ImageSize {
        width: size.width / f,
        height: size.height / f,
    };
    let px = small.pixels();
    let mut data = Vec::with_capacity(images.len() * 4 * px);
    for (img, m) in images.iter().zip(masks) {
        let (r, pm) = pool(img, m, size, f);
        rgb_planes(&r, px, &mut data);
        data.extend(pm.iter().map(|&v| f32::from(v.min(1))));
    }
    Tensor::from_data(
        TensorData::new(data, [images.len(), 4, small.height, small.width]),
        device,
    )
}

/// `[b, 18]` bin labels of waypoint sets.
pub fn label_batch(waypoints: &[&Waypoints], bins: &BinRanges, device: &Device) -> Tensor<2, Int> {
    let mut data = Vec::with_capacity(waypoints.len() * WAYPOINTS * AXES);
    for w in waypoints {
        for (wi, row) in w.iter().enumerate() {
            for (a, v) in row.iter().enumerate() {
                data.push(bins.bin(wi, a, f64::from(*v)) as i64);
            }
        }
    }
    Tensor::from_data(
        TensorData::new(data, [waypoints.len(), WAYPOINTS * AXES]),
        device,
    )
}
