//! Grounding an instruction's references in a frame: region proposals from the objectness
//! segmenter, each proposal's crop embedded and compared with the database's crops
//! (`P(o | b)`), each reference embedded and compared with the database's phrases
//! (`P(o | r)`), and `Align(b, r)` picking the box a reference means
//! (REFERENCE.md A, "Few-shot object grounding").
//!
//! The database is embedded once per snapshot ([`EmbeddedDatabase`]); a frame then costs one
//! segmenter pass and one crop-embedding batch.

use burn::tensor::Device;

use aviary_sim::object_database::ObjectDatabase;
use aviary_sim::object_database::crops::crop_box;

use super::alignment::{IMAGE_VARIANCE, KernelDensity, PHRASE_VARIANCE, align};
use super::models::GroundingModels;
use super::region_proposals::{Proposal, components, objectness_maps};
use crate::LearnError;

/// Margin of a proposal's crop, as the database's crops have (a fraction of the box's
/// larger side on every side).
pub const CROP_MARGIN: f64 = 0.1;

/// A database snapshot in embedding space: every object's crops and phrases embedded.
#[derive(Debug, Clone)]
pub struct EmbeddedDatabase {
    /// Object names, in the database's order.
    pub names: Vec<String>,
    /// The database's snapshot id (what a job records it used).
    pub snapshot: String,
    /// Kernel densities over the crop embeddings.
    pub images: KernelDensity,
    /// Kernel densities over the phrase embeddings.
    pub phrases: KernelDensity,
}

impl EmbeddedDatabase {
    /// Embeds every entry of `db` with `models` (on `device`). At least one object.
    pub fn new(
        models: &GroundingModels,
        db: &ObjectDatabase,
        device: &Device,
    ) -> Result<Self, LearnError> {
        let mut images = Vec::with_capacity(db.len());
        let mut phrases = Vec::with_capacity(db.len());
        for e in db.entries() {
            images.push(
                models
                    .crops
                    .embed(&e.images().iter().collect::<Vec<_>>(), device)?,
            );
            let p: Vec<&str> = e.phrases().iter().map(String::as_str).collect();
            phrases.push(models.phrases.embed(&p, device)?);
        }
        Ok(Self {
            names: db.entries().iter().map(|e| e.name().to_string()).collect(),
            snapshot: db.snapshot_id(),
            images: KernelDensity::new(IMAGE_VARIANCE, images)?,
            phrases: KernelDensity::new(PHRASE_VARIANCE, phrases)?,
        })
    }

    /// `P(o | r)` of each reference text.
    pub fn reference_posteriors(
        &self,
        models: &GroundingModels,
        references: &[&str],
        device: &Device,
    ) -> Result<Vec<Vec<f32>>, LearnError> {
        Ok(models
            .phrases
            .embed(references, device)?
            .iter()
            .map(|e| self.phrases.posterior(e))
            .collect())
    }
}

/// What one reference means in one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct ReferenceGrounding {
    /// The reference's text.
    pub text: String,
    /// The database object the text most likely names, and `P(o | r)` of it.
    pub object: (String, f32),
    /// `Align(b, r)` of each proposal.
    pub alignment: Vec<f32>,
    /// The proposal with the highest alignment, if there is any proposal.
    pub best: Option<usize>,
    /// Per pixel (row-major), `sum_o P(o|b) P(o|r)` of the proposal whose component the
    /// pixel is in (the chance that this pixel's object is the reference's), else 0.
    pub mask: Vec<f32>,
}

/// One frame's grounding.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameGrounding {
    /// Frame width, pixels.
    pub width: usize,
    /// Frame height, pixels.
    pub height: usize,
    /// The proposals.
    pub proposals: Vec<Proposal>,
    /// Each proposal's most likely database object and `P(o | b)` of it.
    pub box_objects: Vec<(String, f32)>,
    /// Each reference's grounding, in the order given.
    pub references: Vec<ReferenceGrounding>,
}

fn argmax(v: &[f32]) -> Option<usize> {
    (0..v.len()).max_by(|&a, &b| v[a].total_cmp(&v[b]))
}

/// Grounds `references` (`(text, P(o | r))`, from
/// [`EmbeddedDatabase::reference_posteriors`]) in each RGB8 frame of the models' frame size.
pub fn ground_frames(
    models: &GroundingModels,
    db: &EmbeddedDatabase,
    frames: &[&[u8]],
    references: &[(String, Vec<f32>)],
    device: &Device,
) -> Result<Vec<FrameGrounding>, LearnError> {
    let size = models.frame_size();
    let maps = objectness_maps(&models.objectness, frames, size, device)?;
    let mut out = Vec::with_capacity(frames.len());
    for (rgb, prob) in frames.iter().zip(&maps) {
        let proposals = components(prob, size);
        let img = image::RgbImage::from_raw(size.width as u32, size.height as u32, rgb.to_vec())
            .ok_or_else(|| LearnError::Sim("frame is not of the segmenter's size".into()))?;
        let crops: Vec<image::RgbImage> = proposals
            .iter()
            .filter_map(|p| crop_box(&img, p.bbox, CROP_MARGIN))
            .collect();
        // Every proposal has a non-empty box, so every one has a crop.
        let refs: Vec<&image::RgbImage> = crops.iter().collect();
        let posteriors: Vec<Vec<f32>> = models
            .crops
            .embed(&refs, device)?
            .iter()
            .map(|e| db.images.posterior(e))
            .collect();
        let box_objects = posteriors
            .iter()
            .map(|p| argmax(p).map_or((String::new(), 0.0), |o| (db.names[o].clone(), p[o])))
            .collect();
        let objectness: Vec<f32> = proposals.iter().map(|p| p.objectness).collect();
        let grounded = references
            .iter()
            .map(|(text, pr)| {
                let alignment = align(&posteriors, &objectness, pr);
                let mut mask = vec![0f32; size.pixels()];
                for (p, pb) in proposals.iter().zip(&posteriors) {
                    let agree: f32 = pb.iter().zip(pr).map(|(a, b)| a * b).sum();
                    for &i in &p.pixels {
                        mask[i as usize] = agree;
                    }
                }
                let object =
                    argmax(pr).map_or((String::new(), 0.0), |o| (db.names[o].clone(), pr[o]));
                ReferenceGrounding {
                    text: text.clone(),
                    object,
                    best: argmax(&alignment),
                    alignment,
                    mask,
                }
            })
            .collect();
        out.push(FrameGrounding {
            width: size.width,
            height: size.height,
            proposals,
            box_objects,
            references: grounded,
        });
    }
    Ok(out)
}
