//! Batches of samples as network inputs and targets, and weights as bytes (what crosses the
//! learner/worker boundary).

use burn::module::Module;
use burn::store::{ModuleSnapshot, SafetensorsStore};
use burn::tensor::{Device, Int, Tensor, TensorData};

use crate::LearnError;
use crate::bins::{AXES, BinRanges, WAYPOINTS};

use super::sample::{ImageSize, Waypoints, pool, rgb_planes};

/// `[b, 3, h, w]` RGB in [0, 1] from row-major RGB8 images.
pub fn rgb_batch(images: &[&[u8]], size: ImageSize, device: &Device) -> Tensor<4> {
    let px = size.pixels();
    let mut data = Vec::with_capacity(images.len() * 3 * px);
    for img in images {
        rgb_planes(img, px, &mut data);
    }
    Tensor::from_data(
        TensorData::new(data, [images.len(), 3, size.height, size.width]),
        device,
    )
}

/// `[b, 1, h, w]` masks in {0, 1}.
pub fn mask_batch(masks: &[&[u8]], size: ImageSize, device: &Device) -> Tensor<4> {
    let data: Vec<f32> = masks
        .iter()
        .flat_map(|m| m.iter().map(|&v| f32::from(v.min(1))))
        .collect();
    Tensor::from_data(
        TensorData::new(data, [masks.len(), 1, size.height, size.width]),
        device,
    )
}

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

/// A tensor's values as `f32`s.
pub fn to_vec<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>, LearnError> {
    t.into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .map_err(|e| LearnError::Sim(format!("reading a tensor: {e:?}")))
}

/// A module's weights (and batch-norm statistics) as safetensors bytes.
pub fn weights_to_bytes<M: Module + ModuleSnapshot>(model: &M) -> Result<Vec<u8>, LearnError> {
    let mut store = SafetensorsStore::from_bytes(None);
    model
        .save_into(&mut store)
        .map_err(|e| LearnError::Sim(format!("serialising weights: {e}")))?;
    store
        .get_bytes()
        .map_err(|e| LearnError::Sim(format!("serialising weights: {e}")))
}

/// Loads weights from safetensors bytes into `model` (which must have the same architecture).
pub fn weights_from_bytes<M: Module + ModuleSnapshot>(
    mut model: M,
    bytes: &[u8],
) -> Result<M, LearnError> {
    let mut store = SafetensorsStore::from_bytes(Some(bytes.to_vec()));
    let r = model
        .load_from(&mut store)
        .map_err(|e| LearnError::Sim(format!("loading weights: {e}")))?;
    if !r.errors.is_empty() || !r.missing.is_empty() || !r.unused.is_empty() {
        return Err(LearnError::Sim(format!(
            "weights do not fit the model: errors {:?}, missing {:?}, unused {:?}",
            r.errors,
            r.missing.iter().map(|m| &m.0).collect::<Vec<_>>(),
            r.unused
        )));
    }
    Ok(model)
}
