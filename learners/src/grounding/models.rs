//! The trained grounding networks as one directory of checkpoints:
//!
//! ```text
//! <dir>/
//!   objectness/        U-Net: RGB frame -> landmark logits (region proposals, masks)
//!   crop_embedding/    32x32 crop -> 32-number embedding
//!   phrase_embedding/  character n-grams -> 32-number embedding
//! ```
//!
//! Nothing about any particular object is stored here: objects enter only through the
//! database, which is why adding one changes no file of this directory
//! ([`model_checksums`] is how tests and jobs show it).

use std::path::Path;

use burn::module::Module;
use burn::tensor::Device;

use crate::LearnError;
use crate::checkpoint::{self, Architecture};
use crate::tensors::ImageSize;
use crate::unet::{UNet, UNetConfig};

use super::crop_embedding::CropEmbedding;
use super::phrase_embedding::PhraseEmbedding;

/// Subdirectory of the objectness segmenter.
pub const OBJECTNESS_DIR: &str = "objectness";
/// Subdirectory of the crop embedding.
pub const CROP_DIR: &str = "crop_embedding";
/// Subdirectory of the phrase embedding.
pub const PHRASE_DIR: &str = "phrase_embedding";

/// The three networks (on one device) and the frame size the segmenter takes.
#[derive(Debug, Clone)]
pub struct GroundingModels {
    /// Objectness segmenter.
    pub objectness: UNet,
    /// Its architecture (input size = the frames').
    pub objectness_config: UNetConfig,
    /// Crop embedding.
    pub crops: CropEmbedding,
    /// Phrase embedding.
    pub phrases: PhraseEmbedding,
}

impl GroundingModels {
    /// The frame size the segmenter was built for.
    pub fn frame_size(&self) -> ImageSize {
        ImageSize {
            width: self.objectness_config.width,
            height: self.objectness_config.height,
        }
    }

    /// Copies without autodiff state, for inference.
    pub fn valid(&self) -> Self {
        Self {
            objectness: self.objectness.valid(),
            objectness_config: self.objectness_config.clone(),
            crops: self.crops.valid(),
            phrases: self.phrases.valid(),
        }
    }

    /// Loads the checkpoints of `dir` (verifying their checksums) onto `device`.
    pub fn load(dir: &Path, device: &Device) -> Result<Self, LearnError> {
        let wrong = |sub: &str, want: &str| LearnError::Checkpoint {
            path: dir.join(sub).display().to_string(),
            problem: format!("not a {want} checkpoint"),
        };
        let seg = checkpoint::load_config(&dir.join(OBJECTNESS_DIR))?;
        let Some(objectness_config) = seg.model.config::<UNetConfig>() else {
            return Err(wrong(OBJECTNESS_DIR, "U-Net"));
        };
        let objectness = checkpoint::load_weights(
            &dir.join(OBJECTNESS_DIR),
            objectness_config.init(device),
            false,
        )?;
        if checkpoint::load_config(&dir.join(CROP_DIR))?.model
            != Architecture::fixed(CropEmbedding::ARCHITECTURE)
        {
            return Err(wrong(CROP_DIR, "crop embedding"));
        }
        let crops =
            checkpoint::load_weights(&dir.join(CROP_DIR), CropEmbedding::new(device), false)?;
        if checkpoint::load_config(&dir.join(PHRASE_DIR))?.model
            != Architecture::fixed(PhraseEmbedding::ARCHITECTURE)
        {
            return Err(wrong(PHRASE_DIR, "phrase embedding"));
        }
        let phrases =
            checkpoint::load_weights(&dir.join(PHRASE_DIR), PhraseEmbedding::new(device), false)?;
        Ok(Self {
            objectness,
            objectness_config,
            crops,
            phrases,
        })
    }
}

/// `(relative path, SHA-256)` of every file of a models directory, sorted by path.
pub fn model_checksums(dir: &Path) -> Result<Vec<(String, String)>, LearnError> {
    let mut out = Vec::new();
    for sub in [OBJECTNESS_DIR, CROP_DIR, PHRASE_DIR] {
        let d = dir.join(sub);
        let entries = std::fs::read_dir(&d).map_err(|e| LearnError::Checkpoint {
            path: d.display().to_string(),
            problem: e.to_string(),
        })?;
        for entry in entries.flatten() {
            let path = entry.path();
            if path.is_file() {
                let (_, sha) = checkpoint::sha256_file(&path)?;
                out.push((
                    format!("{sub}/{}", entry.file_name().to_string_lossy()),
                    sha,
                ));
            }
        }
    }
    out.sort();
    Ok(out)
}
