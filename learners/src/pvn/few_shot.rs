//! Few-shot PVN2's perception (REFERENCE.md A "Few-shot object grounding", A2): in place of
//! image features, Stage 1 reads where the instruction's references are. The instruction's
//! object references are spotted and replaced by placeholders; each frame is grounded
//! against the object database ([`crate::grounding`]); each reference's mask, and one mask
//! of every proposed object, is pooled to the feature resolution, projected onto the global
//! map like features are and accumulated by element-wise max; on the egocentric map, the
//! context-grounding map (mask x the placeholder's bi-LSTM context vector, averaged over
//! references) and the all-objects mask go through a learned 1x1 projection to Stage 1's
//! feature channels, so LingUNet's input has the same shape as plain PVN2's.
//!
//! Nothing here knows an object's identity: adding an object to the database extends the
//! policy to it with no network file changed.

use aviary_sim::object_database::ObjectDatabase;
use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use crate::LearnError;
use crate::grounding::{
    EmbeddedDatabase, FrameGrounding, GroundingModels, PLACEHOLDER_CONTEXT, PlaceholderContext,
    SPOT_THRESHOLD, encode_placeholders, ground_frames, ngram_affinity, spot,
};
use crate::tensors::ImageSize;

use super::episode_geometry::StepGeometry;
use super::feature_net::FeatureNet;
use super::oracle_data::OracleEpisode;
use crate::text::Vocabulary;

/// What Stage 1 perceives.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "kebab-case")]
pub enum Pvn2Grounding {
    /// Image features from the feature net (plain PVN2).
    #[default]
    None,
    /// The instruction's references grounded through the object database (few-shot PVN2).
    FewShot,
}

impl Pvn2Grounding {
    /// The JSON spelling.
    pub fn as_str(self) -> &'static str {
        match self {
            Pvn2Grounding::None => "none",
            Pvn2Grounding::FewShot => "few-shot",
        }
    }
}

/// An instruction as the few-shot policy reads it.
#[derive(Debug, Clone, PartialEq)]
pub struct SpottedInstruction {
    /// The words with each reference replaced by the placeholder.
    pub text: String,
    /// Each reference's words and `P(o | r)` over the database's objects, in placeholder
    /// order.
    pub references: Vec<(String, Vec<f32>)>,
}

/// The grounding networks with an embedded object database: what turns an instruction and
/// frames into reference masks.
#[derive(Debug, Clone)]
pub struct FewShotGrounder {
    /// The networks (objectness, crop and phrase embeddings).
    pub models: GroundingModels,
    /// The database they ground against.
    pub db: EmbeddedDatabase,
    phrases: Vec<String>,
}

impl FewShotGrounder {
    /// `models` over `database` (embedded once here).
    pub fn new(
        models: GroundingModels,
        database: &ObjectDatabase,
        device: &Device,
    ) -> Result<Self, LearnError> {
        let db = EmbeddedDatabase::new(&models, database, device)?;
        let phrases = database
            .entries()
            .iter()
            .flat_map(|e| e.phrases().iter().cloned())
            .collect();
        Ok(Self {
            models,
            db,
            phrases,
        })
    }

    /// The frame size the networks ground (the policy's camera must render it).
    pub fn frame_size(&self) -> ImageSize {
        self.models.frame_size()
    }

    /// Spots `instruction`'s references (n-gram affinity to the database's phrases) and
    /// computes each one's `P(o | r)`.
    pub fn spot(
        &self,
        instruction: &str,
        device: &Device,
    ) -> Result<SpottedInstruction, LearnError> {
        let spotted = spot(instruction, ngram_affinity(&self.phrases), SPOT_THRESHOLD);
        let texts: Vec<String> = spotted.references.iter().map(|r| r.text.clone()).collect();
        let refs: Vec<&str> = texts.iter().map(String::as_str).collect();
        let posteriors = if refs.is_empty() {
            Vec::new()
        } else {
            self.db.reference_posteriors(&self.models, &refs, device)?
        };
        Ok(SpottedInstruction {
            text: spotted.text,
            references: texts.into_iter().zip(posteriors).collect(),
        })
    }

    /// Each RGB8 frame's masks at the feature resolution: one plane per reference, then the
    /// all-objects plane; `(K + 1) * (w / 4) * (h / 4)` values per frame, row-major.
    pub fn frame_masks(
        &self,
        frames: &[&[u8]],
        spotted: &SpottedInstruction,
        device: &Device,
    ) -> Result<Vec<Vec<f32>>, LearnError> {
        let mut out = Vec::with_capacity(frames.len());
        for chunk in frames.chunks(32) {
            for g in ground_frames(&self.models, &self.db, chunk, &spotted.references, device)? {
                out.push(pooled_masks(&g));
            }
        }
        Ok(out)
    }
}

/// Average-pools a `w x h` plane by `d` (both divisible by it).
fn pool(plane: &[f32], w: usize, h: usize, d: usize) -> Vec<f32> {
    let (pw, ph) = (w / d, h / d);
    let mut out = vec![0f32; pw * ph];
    for y in 0..ph * d {
        for x in 0..pw * d {
            out[(y / d) * pw + x / d] += plane[y * w + x];
        }
    }
    let area = (d * d) as f32;
    out.iter_mut().for_each(|v| *v /= area);
    out
}

/// A frame's reference masks and its all-objects mask, pooled to the feature resolution.
pub fn pooled_masks(g: &FrameGrounding) -> Vec<f32> {
    let (w, h, d) = (g.width, g.height, FeatureNet::DOWNSCALE);
    let mut out = Vec::with_capacity((g.references.len() + 1) * (w / d) * (h / d));
    for r in &g.references {
        out.extend(pool(&r.mask, w, h, d));
    }
    let mut all = vec![0f32; w * h];
    for p in &g.proposals {
        for &i in &p.pixels {
            if let Some(v) = all.get_mut(i as usize) {
                *v = 1.0;
            }
        }
    }
    out.extend(pool(&all, w, h, d));
    out
}

/// One recorded flight as the few-shot Stage 1 trains on it.
#[derive(Debug, Clone, PartialEq)]
pub struct GroundedEpisode {
    /// The instruction with placeholders.
    pub text: String,
    /// References spotted (mask planes per step: this plus one).
    pub references: usize,
    /// Each step's pooled masks ([`FewShotGrounder::frame_masks`]).
    pub masks: Vec<Vec<f32>>,
}

/// Grounds every step of every flight of `episodes` (frames of the grounder's size).
pub fn ground_episodes(
    grounder: &FewShotGrounder,
    episodes: &[OracleEpisode],
    device: &Device,
    progress: &mut dyn FnMut(usize),
) -> Result<Vec<GroundedEpisode>, LearnError> {
    let mut out = Vec::with_capacity(episodes.len());
    for (i, ep) in episodes.iter().enumerate() {
        let spotted = grounder.spot(&ep.instruction, device)?;
        let frames: Vec<&[u8]> = ep.steps.iter().map(|s| s.rgb.as_slice()).collect();
        let masks = grounder.frame_masks(&frames, &spotted, device)?;
        out.push(GroundedEpisode {
            text: spotted.text,
            references: spotted.references.len(),
            masks,
        });
        progress(i + 1);
    }
    Ok(out)
}

/// The global reference masks of one flight, accumulated by element-wise max.
#[derive(Debug, Clone)]
pub struct MaskMap {
    planes: Vec<Vec<f32>>,
}

impl MaskMap {
    /// An empty map of `planes` planes (references plus one) over `cells x cells`.
    pub fn new(planes: usize, cells: usize) -> Self {
        Self {
            planes: vec![vec![0.0; cells * cells]; planes],
        }
    }

    /// Projects one frame's pooled masks through `step` onto the global map, keeps each
    /// cell's maximum, and returns the egocentric planes `[planes * e * e]`.
    pub fn observe(&mut self, masks: &[f32], step: &StepGeometry) -> Vec<f32> {
        let n = self.planes.len().max(1);
        let per = masks.len() / n;
        let e2 = step.ego.cells * step.ego.cells;
        let mut ego = Vec::with_capacity(self.planes.len() * e2);
        for (k, global) in self.planes.iter_mut().enumerate() {
            let Some(plane) = masks.get(k * per..(k + 1) * per) else {
                ego.extend(std::iter::repeat_n(0.0, e2));
                continue;
            };
            for (g, v) in global.iter_mut().zip(step.plan.sampler.sample_plane(plane)) {
                *g = g.max(v);
            }
            ego.extend(step.to_ego.sample_plane(global));
        }
        ego
    }

    /// The global planes (references, then all objects), row-major over the global grid.
    pub fn planes(&self) -> &[Vec<f32>] {
        &self.planes
    }
}

/// The trainable part of few-shot perception: the placeholder contexts and the projection
/// of (context-grounding map, all-objects mask) to Stage 1's feature channels.
#[derive(Module, Debug)]
pub struct GroundingHead {
    /// The bi-LSTM over the placeholder text.
    pub context: PlaceholderContext,
    project: Linear,
}

impl GroundingHead {
    /// Fresh weights for a vocabulary of `vocabulary` ids, projecting to `channels`.
    pub fn new(vocabulary: usize, channels: usize, device: &Device) -> Self {
        Self {
            context: PlaceholderContext::new(vocabulary, device),
            project: LinearConfig::new(PLACEHOLDER_CONTEXT + 1, channels).init(device),
        }
    }

    /// The context vectors `[K, PLACEHOLDER_CONTEXT]` of a placeholder text's word ids, or `None`
    /// without a placeholder.
    pub fn contexts(&self, vocab: &Vocabulary, text: &str, device: &Device) -> Option<Tensor<2>> {
        let (ids, positions) = encode_placeholders(vocab, text);
        self.context.forward(&ids, &positions, device)
    }

    /// Stage 1's perceived maps `[t, channels, e, e]` from `t` steps' egocentric planes
    /// `[t, K + 1, e, e]` (K references, then all objects) and the references' contexts.
    pub fn maps(&self, planes: Tensor<4>, contexts: Option<Tensor<2>>) -> Tensor<4> {
        let [t, p, e, _] = planes.dims();
        let device = planes.device();
        let k = p.saturating_sub(1);
        let all = planes.clone().narrow(1, k, 1).reshape([t, 1, e * e]);
        let ctx = match contexts {
            Some(c) if k > 0 => {
                let kc = c.dims()[0].min(k);
                let refs = planes.narrow(1, 0, kc).reshape([t, kc, e * e]);
                let c = c.narrow(0, 0, kc).transpose().unsqueeze::<3>();
                let c = Tensor::cat(vec![c; t], 0);
                c.matmul(refs).div_scalar(kc as f32)
            }
            _ => Tensor::zeros([t, PLACEHOLDER_CONTEXT, e * e], &device),
        };
        let x = Tensor::cat(vec![ctx, all], 1).swap_dims(1, 2);
        let y = self.project.forward(x).swap_dims(1, 2);
        let c = y.dims()[1];
        y.reshape([t, c, e, e])
    }
}

/// `[t, planes, e, e]` from `t` steps' egocentric planes.
pub fn planes_tensor(steps: &[Vec<f32>], planes: usize, e: usize, device: &Device) -> Tensor<4> {
    let t = steps.len();
    let mut data = Vec::with_capacity(t * planes * e * e);
    for s in steps {
        data.extend_from_slice(s);
        data.resize(data.len() + (planes * e * e).saturating_sub(s.len()), 0.0);
    }
    Tensor::from_data(TensorData::new(data, [t, planes, e, e]), device)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::tensors::to_vec;

    #[test]
    fn masks_accumulate_by_maximum_where_the_camera_looks() {
        use crate::pvn::stage1::{Stage1Config, global_grid};
        use aviary_sim::episode::vision::VisionConfig;
        let cfg = Stage1Config::default();
        let vision = VisionConfig::default();
        let global = global_grid(&cfg, [0.0, 0.0], [4.7, 4.7]);
        let step = StepGeometry::new(&cfg, &global, [1.0, 2.35, 0.7, 0.0, 0.0, 0.0], &vision);
        let (w, h) = (
            vision.intrinsics.width as usize / FeatureNet::DOWNSCALE,
            vision.intrinsics.height as usize / FeatureNet::DOWNSCALE,
        );
        // One reference seen everywhere in the frame, no object proposed.
        let mut frame = vec![1.0; w * h];
        frame.extend(vec![0.0; w * h]);
        let mut map = MaskMap::new(2, global.cells);
        let ego = map.observe(&frame, &step);
        let seen = step.plan.coverage();
        assert_eq!(
            map.planes()[0],
            step.plan.sampler.sample_plane(&frame[..w * h])
        );
        assert!(
            map.planes()[0]
                .iter()
                .zip(&seen)
                .all(|(m, c)| (m - c).abs() < 1e-5)
        );
        assert!(map.planes()[1].iter().all(|&v| v == 0.0));
        let e2 = cfg.ego_cells * cfg.ego_cells;
        assert_eq!(ego.len(), 2 * e2);
        assert_eq!(ego[..e2], step.to_ego.sample_plane(&map.planes()[0])[..]);
        // A later frame that sees nothing there keeps what was seen (max, not a blend).
        let before = map.planes()[0].clone();
        map.observe(&vec![0.0; 2 * w * h], &step);
        assert_eq!(map.planes()[0], before);
        assert!(before.iter().any(|&v| v > 0.9) && before.contains(&0.0));
    }

    #[test]
    fn pooling_averages_blocks() {
        let plane: Vec<f32> = (0..16).map(|i| i as f32).collect();
        // 4x4 -> 2x2 blocks of {0,1,4,5}, {2,3,6,7}, ...
        assert_eq!(pool(&plane, 4, 4, 2), vec![2.5, 4.5, 10.5, 12.5]);
    }

    #[test]
    fn without_references_the_maps_see_only_the_all_objects_plane() {
        let device = Device::flex();
        let head = crate::seeded_init::seeded(&device, 3, |d| GroundingHead::new(5, 4, d));
        let e = 2;
        // One step, one plane (all objects), one cell set.
        let planes = planes_tensor(&[vec![1.0, 0.0, 0.0, 0.0]], 1, e, &device);
        let a = to_vec(head.maps(planes, None)).unwrap();
        let zero = planes_tensor(&[vec![0.0; 4]], 1, e, &device);
        let b = to_vec(head.maps(zero, None)).unwrap();
        // The cell with an object differs from the empty map; the others are the bias.
        for ch in 0..4 {
            assert_ne!(a[ch * 4], b[ch * 4]);
            for cell in 1..4 {
                assert_eq!(a[ch * 4 + cell], b[ch * 4 + cell]);
            }
        }
    }

    #[test]
    fn the_context_map_is_the_mean_over_references_of_mask_times_context() {
        let device = Device::flex();
        let head = crate::seeded_init::seeded(&device, 3, |d| GroundingHead::new(5, 3, d));
        let e = 1;
        // Two references and the all-objects plane on a 1x1 map.
        let planes = planes_tensor(&[vec![1.0, 0.5, 1.0]], 3, e, &device);
        let c = Tensor::<2>::from_data(
            TensorData::new(
                (0..2 * PLACEHOLDER_CONTEXT)
                    .map(|i| (i % 7) as f32 / 7.0)
                    .collect(),
                [2, PLACEHOLDER_CONTEXT],
            ),
            &device,
        );
        let got = to_vec(head.maps(planes, Some(c.clone()))).unwrap();
        // By hand: ctx = (1.0 c0 + 0.5 c1) / 2, then the projection of [ctx, 1.0].
        let cv = to_vec(c).unwrap();
        let mut x: Vec<f32> = (0..PLACEHOLDER_CONTEXT)
            .map(|j| (cv[j] + 0.5 * cv[PLACEHOLDER_CONTEXT + j]) / 2.0)
            .collect();
        x.push(1.0);
        let input =
            Tensor::<2>::from_data(TensorData::new(x, [1, PLACEHOLDER_CONTEXT + 1]), &device);
        let want = to_vec(head.project.forward(input)).unwrap();
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() < 1e-5, "{got:?} vs {want:?}");
        }
    }
}
