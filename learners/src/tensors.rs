//! Tensors to and from plain data, for every learner: images (row-major RGB8 and masks) as
//! network inputs, a tensor's values, and a module's weights as safetensors bytes (what
//! crosses the learner/worker boundary and a Ray actor's).

use burn::module::Module;
use burn::store::{ModuleSnapshot, SafetensorsStore};
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use crate::LearnError;

/// The size of an image, pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ImageSize {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
}

impl ImageSize {
    /// Pixels per image.
    pub fn pixels(&self) -> usize {
        self.width * self.height
    }
}

/// Fills `out` (channel-major, `[3, h, w]`) with the RGB of `rgb` scaled to [0, 1].
pub fn rgb_planes(rgb: &[u8], pixels: usize, out: &mut Vec<f32>) {
    for c in 0..3 {
        out.extend((0..pixels).map(|i| f32::from(rgb[3 * i + c]) / 255.0));
    }
}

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
