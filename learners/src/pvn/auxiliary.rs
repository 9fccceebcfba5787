//! Stage 1's auxiliary objectives (drif's 2019 `UseAux`, REFERENCE.md A2), whose labels are
//! free in simulation (the layout and the landmarks each instruction names):
//! - the **grounding map**: a 1x1 kernel computed from the sentence embedding turns the map's
//!   features into 3 channels that join LingUNet's input; its first channel is trained to
//!   mark the landmarks the instruction mentions (`grounding`);
//! - **landmark classes** from the map's features at each landmark's cell (`class_map`),
//!   so the feature net learns what the objects are;
//! - **mentioned landmarks** from the sentence embedding alone (`lang`), so the text encoder
//!   learns which words name which objects.
//!
//! drif's weights are 1.0 each ([`AuxWeights::drif`]); a run's default is none of them
//! (measured worse at aviary's 2,000-step budget, BENCHMARKS.md); 0 turns a loss (and its
//! head) off.

use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::activation::log_softmax;
use burn::tensor::{Device, Int, Tensor, TensorData};

use super::episode_geometry::EpisodeGeometry;
use super::oracle_data::OracleEpisode;
pub use super::stage1_config::{AuxWeights, GROUNDING_CHANNELS};

/// A landmark cell counts for the losses once this much of it has been observed.
const OBSERVED: f32 = 0.5;

/// The heads the auxiliary objectives add to Stage 1.
#[derive(Module, Debug)]
pub struct AuxHeads {
    /// Sentence embedding -> the grounding map's `[3, features]` 1x1 kernel.
    pub gate: Option<Linear>,
    /// A map cell's features -> landmark-class logits.
    pub class_map: Option<Linear>,
    /// Sentence embedding -> per-class "mentioned" logits.
    pub lang: Option<Linear>,
}

impl AuxHeads {
    /// Fresh heads over `features` channels and `embedding`-wide sentences for `classes`
    /// landmark classes.
    pub fn new(
        grounding_map: bool,
        weights: &AuxWeights,
        features: usize,
        embedding: usize,
        classes: usize,
        device: &Device,
    ) -> Self {
        Self {
            gate: grounding_map
                .then(|| LinearConfig::new(embedding, GROUNDING_CHANNELS * features).init(device)),
            class_map: (weights.class_map > 0.0)
                .then(|| LinearConfig::new(features, classes).init(device)),
            lang: (weights.lang > 0.0).then(|| LinearConfig::new(embedding, classes).init(device)),
        }
    }

    /// The grounding map `[b, 3, e, e]` of egocentric features `[b, c, e, e]` under each
    /// sample's sentence embedding `[b, embedding]`; `None` without the gate.
    pub fn grounding_map(&self, features: Tensor<4>, text: Tensor<2>) -> Option<Tensor<4>> {
        let gate = self.gate.as_ref()?;
        let [b, c, h, w] = features.dims();
        let kernel = gate
            .forward(l2_normalised(text))
            .reshape([b, GROUNDING_CHANNELS, c]);
        Some(
            kernel
                .matmul(features.reshape([b, c, h * w]))
                .reshape([b, GROUNDING_CHANNELS, h, w]),
        )
    }
}

/// `x` `[b, n]` with each row scaled to unit length (as LingUNet reads the sentence).
fn l2_normalised(x: Tensor<2>) -> Tensor<2> {
    let norm = x.clone().powi_scalar(2).sum_dim(1).sqrt().clamp_min(1e-6);
    x.div(norm)
}

/// The auxiliary labels of one flight: which cells of which steps hold an observed landmark.
#[derive(Debug, Clone, Default)]
pub struct AuxLabels {
    /// Flat indices `step * e * e + cell` of observed landmark cells on each step's ego map.
    pub cells: Vec<usize>,
    /// The class of the landmark at each of `cells`.
    pub classes: Vec<usize>,
    /// 1 where the landmark at each of `cells` is mentioned by the instruction, else 0.
    pub mentioned: Vec<f32>,
    /// Multi-hot over the classes: the instruction's mentioned landmarks (empty when the
    /// flight does not say).
    pub lang: Vec<f32>,
}

impl AuxLabels {
    /// The labels of `ep` over its geometry `geo` (`classes` landmark classes).
    pub fn new(ep: &OracleEpisode, geo: &EpisodeGeometry, classes: usize) -> Self {
        let mut out = Self::default();
        for (t, (step, cov)) in geo.steps.iter().zip(&geo.coverage).enumerate() {
            let e = step.ego.cells;
            for l in &ep.landmarks {
                let p = aviary_sim::math::DVec2::new(l.position[0], l.position[1]);
                let (Some((r, c)), Some((gr, gc))) = (step.ego.cell_of(p), geo.global.cell_of(p))
                else {
                    continue;
                };
                if cov[gr * geo.global.cells + gc] < OBSERVED || l.class >= classes {
                    continue;
                }
                out.cells.push(t * e * e + r * e + c);
                out.classes.push(l.class);
                out.mentioned.push(if ep.mentioned.contains(&l.class) {
                    1.0
                } else {
                    0.0
                });
            }
        }
        if !ep.mentioned.is_empty() {
            out.lang = vec![0.0; classes];
            for &c in ep.mentioned.iter().filter(|&&c| c < classes) {
                out.lang[c] = 1.0;
            }
        }
        out
    }
}

/// Mean binary cross-entropy of `logits` against 0/1 `targets`, computed stably.
fn bce(logits: Tensor<1>, targets: Tensor<1>) -> Tensor<1> {
    let relu = logits.clone().clamp_min(0.0);
    let softplus = logits.clone().abs().neg().exp().log1p();
    (relu - logits * targets + softplus).mean()
}

/// The weighted sum of the auxiliary losses of one flight: `features` `[t, c, e, e]` (the
/// egocentric maps LingUNet read), its `grounding` map `[t, 3, e, e]`, the sentence
/// embedding `text` `[1, embedding]`. Zero when no head has labels.
pub fn aux_loss(
    heads: &AuxHeads,
    weights: &AuxWeights,
    features: Tensor<4>,
    grounding: Option<Tensor<4>>,
    text: Tensor<2>,
    labels: &AuxLabels,
) -> Tensor<1> {
    let device = features.device();
    let mut total = Tensor::<1>::zeros([1], &device);
    let m = labels.cells.len();
    let [t, c, h, w] = features.dims();
    let index = || {
        let idx: Vec<i64> = labels.cells.iter().map(|&i| i as i64).collect();
        Tensor::<1, Int>::from_data(TensorData::new(idx, [m]), &device)
    };
    if m > 0
        && weights.class_map > 0.0
        && let Some(head) = &heads.class_map
    {
        let cells = features
            .clone()
            .permute([0, 2, 3, 1])
            .reshape([t * h * w, c])
            .select(0, index());
        let logp = log_softmax(head.forward(cells), 1);
        let cls: Vec<i64> = labels.classes.iter().map(|&k| k as i64).collect();
        let targets = Tensor::<2, Int>::from_data(TensorData::new(cls, [m, 1]), &device);
        let picked = logp.gather(1, targets).mean().neg();
        total = total + picked.mul_scalar(weights.class_map);
    }
    if m > 0
        && weights.grounding > 0.0
        && let Some(g) = grounding
    {
        let logits = g.narrow(1, 0, 1).reshape([t * h * w]).select(0, index());
        let targets =
            Tensor::<1>::from_data(TensorData::new(labels.mentioned.clone(), [m]), &device);
        total = total + bce(logits, targets).mul_scalar(weights.grounding);
    }
    if !labels.lang.is_empty()
        && weights.lang > 0.0
        && let Some(head) = &heads.lang
    {
        let k = labels.lang.len();
        let logits = head.forward(text).reshape([k]);
        let targets = Tensor::<1>::from_data(TensorData::new(labels.lang.clone(), [k]), &device);
        total = total + bce(logits, targets).mul_scalar(weights.lang);
    }
    total
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tensors::to_vec;

    #[test]
    fn the_weights_validate_and_the_grounding_loss_needs_its_map() {
        assert!(AuxWeights::drif().validate(true).is_ok());
        assert_eq!(
            AuxWeights::drif().validate(false).map_err(|e| e.field),
            Err("grounding".to_string())
        );
        assert!(AuxWeights::none().validate(false).is_ok());
        assert_eq!(AuxWeights::default(), AuxWeights::none());
        let bad = AuxWeights {
            lang: -1.0,
            ..AuxWeights::drif()
        };
        assert_eq!(bad.validate(true).map_err(|e| e.field), Err("lang".into()));
    }

    #[test]
    fn the_losses_are_those_of_hand_computed_logits() {
        let device = Device::flex();
        // One step, 2 feature channels, a 2x2 map, 3 classes; zero heads give uniform
        // predictions: ln 3 for the class, ln 2 for each binary decision.
        let mut heads = AuxHeads::new(true, &AuxWeights::drif(), 2, 4, 3, &device);
        let zero = |l: Linear| {
            let w = l.weight.val().zeros_like();
            let b = l.bias.as_ref().map(|b| b.val().zeros_like());
            Linear {
                weight: burn::module::Param::from_tensor(w),
                bias: b.map(burn::module::Param::from_tensor),
            }
        };
        heads.gate = heads.gate.map(zero);
        heads.class_map = heads.class_map.map(zero);
        heads.lang = heads.lang.map(zero);
        let features = Tensor::<4>::ones([1, 2, 2, 2], &device);
        let text = Tensor::<2>::ones([1, 4], &device);
        let g = heads.grounding_map(features.clone(), text.clone());
        assert_eq!(g.as_ref().map(|g| g.dims()), Some([1, 3, 2, 2]));
        let labels = AuxLabels {
            cells: vec![1, 3],
            classes: vec![0, 2],
            mentioned: vec![1.0, 0.0],
            lang: vec![1.0, 0.0, 0.0],
        };
        let loss = aux_loss(&heads, &AuxWeights::drif(), features, g, text, &labels);
        let v = to_vec(loss).unwrap_or_default()[0];
        let want = 3f32.ln() + 2f32.ln() + 2f32.ln();
        assert!((v - want).abs() < 1e-5, "{v} vs {want}");
        // Without labels the losses vanish.
        let none = aux_loss(
            &heads,
            &AuxWeights::drif(),
            Tensor::ones([1, 2, 2, 2], &device),
            None,
            Tensor::ones([1, 4], &device),
            &AuxLabels::default(),
        );
        assert_eq!(to_vec(none).unwrap_or_default(), vec![0.0]);
    }
}
