//! PVN2's Stage 1 (REFERENCE.md A, A2): frames -> feature net -> projection onto the global
//! map -> leaky integrator -> egocentric map at each step -> (the language-gated grounding
//! map joins it) -> LingUNet under the instruction -> trajectory- and goal-visitation
//! distributions over the egocentric cells plus "outside". Trained by soft cross-entropy
//! against labels from the ground-truth path, masked by what the drone has observed so far
//! (the near-field wedge at every frame's pose included), plus the auxiliary losses of
//! [`super::auxiliary`].

use aviary_sim::episode::vision::VisionConfig;
use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};

use crate::LearnError;
use crate::checkpoint::{self, Architecture, CheckpointConfig};
use crate::lingunet::{LingUNet, VisitationLogits};
use crate::tensors::ImageSize;
use crate::tensors::{rgb_batch, to_vec};

use super::auxiliary::{AuxHeads, AuxLabels, AuxWeights, aux_loss};
pub use super::episode_geometry::{EpisodeGeometry, StepGeometry, global_grid};
use super::episode_geometry::{accumulate, wedge};
use super::feature_net::FeatureNet;
use super::few_shot::{GroundedEpisode, GroundingHead, MaskMap, Pvn2Grounding, planes_tensor};
use super::integrator::LeakyIntegrator;
use super::oracle_data::OracleEpisode;
pub use super::stage1_config::{NearField, Stage1Config, TrajectoryLabel};
use super::visitation::soft_cross_entropy;
use crate::ground_map::grid::MapGrid;
use crate::grounding::encode_placeholders;
use crate::text::{TextEncoder, TextEncoderConfig, Vocabulary};
use aviary_sim::world::landmarks::class_count;

impl Stage1Config {
    /// The networks, freshly initialised, for a vocabulary of `vocabulary` ids.
    pub fn init(&self, vocabulary: usize, device: &Device) -> Stage1 {
        self.init_with(Pvn2Grounding::None, vocabulary, device)
    }

    /// The networks perceiving through `grounding`, freshly initialised.
    pub fn init_with(
        &self,
        grounding: Pvn2Grounding,
        vocabulary: usize,
        device: &Device,
    ) -> Stage1 {
        let few_shot = grounding == Pvn2Grounding::FewShot;
        // A few-shot policy never sees object identity: no class or mention heads.
        let weights = if few_shot {
            AuxWeights {
                grounding: self.aux.grounding,
                ..AuxWeights::none()
            }
        } else {
            self.aux.clone()
        };
        Stage1 {
            features: (!few_shot).then(|| FeatureNet::new(self.feature_channels, device)),
            grounding: few_shot
                .then(|| GroundingHead::new(vocabulary.max(1), self.feature_channels, device)),
            text: TextEncoderConfig {
                vocabulary: vocabulary.max(1),
                embedding: self.embedding,
                hidden: self.embedding,
            }
            .init(device),
            lingunet: self.lingunet.init(device),
            aux: AuxHeads::new(
                self.grounding_map,
                &weights,
                self.feature_channels,
                self.embedding,
                class_count(),
                device,
            ),
        }
    }
}

/// Stage 1's networks.
#[derive(Module, Debug)]
pub struct Stage1 {
    /// Per-frame features (plain PVN2).
    pub features: Option<FeatureNet>,
    /// Grounded perception in place of features (few-shot PVN2).
    pub grounding: Option<GroundingHead>,
    /// The instruction encoder.
    pub text: TextEncoder,
    /// The map-to-distribution network.
    pub lingunet: LingUNet,
    /// The grounding map's gate and the auxiliary objectives' heads.
    pub aux: AuxHeads,
}

/// What Stage 1 computed for a batch of steps besides its distributions (the auxiliary
/// losses' inputs).
pub struct Stage1Outputs {
    /// The visitation logits.
    pub logits: VisitationLogits,
    /// The egocentric feature maps LingUNet read, `[t, c, e, e]`.
    pub features: Tensor<4>,
    /// The grounding map `[t, 3, e, e]`, when on.
    pub grounding: Option<Tensor<4>>,
    /// The sentence embedding `[1, embedding]`.
    pub text: Tensor<2>,
}

fn plane(values: Vec<f32>, n: usize, device: &Device) -> Tensor<3> {
    Tensor::from_data(TensorData::new(values, [1, n, n]), device)
}

/// One step's inputs in the drone's frame.
#[derive(Debug, Clone)]
pub struct EgoStep {
    /// LingUNet's input `[1, features + 3, e, e]`: the integrated features, the observed-so-far
    /// coverage, inside-the-world and the start marker.
    pub input: Tensor<4>,
    /// Observed-so-far coverage, `e * e`, row-major (Stage 2's structure map).
    pub coverage: Vec<f32>,
    /// Inside the world, `e * e`.
    pub inside: Vec<f32>,
}

/// The global map of one flight, integrated frame by frame: what training replays over a
/// recorded episode and what a flying policy keeps between steps.
#[derive(Debug, Clone)]
pub struct FlightMap {
    /// The global grid.
    pub global: MapGrid,
    features: Option<Tensor<3>>,
    /// Observed-so-far coverage of the global map (start wedge included).
    pub coverage: Vec<f32>,
    /// The start marker.
    pub start: Vec<f32>,
    integrator: LeakyIntegrator,
}

impl FlightMap {
    /// An empty map over `global` for a flight starting at `start_pose`.
    pub fn new(cfg: &Stage1Config, global: MapGrid, start_pose: [f32; 6]) -> Self {
        let start = wedge(&global, start_pose);
        Self {
            global,
            features: None,
            coverage: start.clone(),
            start,
            integrator: LeakyIntegrator { lambda: cfg.lambda },
        }
    }

    /// Integrates one frame's features `[c, h, w]` seen through `step`, and returns the
    /// step's egocentric inputs.
    pub fn observe(&mut self, frame: Tensor<3>, step: &StepGeometry) -> EgoStep {
        let device = frame.device();
        let n = self.global.cells;
        let c = frame.dims()[0];
        let obs = step.plan.sample_map(frame, n);
        let frame_cov = step.plan.coverage();
        let cov = Tensor::from_data(TensorData::new(frame_cov, [n, n]), &device);
        let map = self
            .features
            .take()
            .unwrap_or_else(|| Tensor::zeros([c, n, n], &device));
        let map = self.integrator.blend(map, obs, cov);
        let e = step.ego.cells;
        let ego_feats = step.to_ego.sample(map.clone()).reshape([c, e, e]);
        self.features = Some(map);
        let (coverage, inside, start) = self.observe_structure(step);
        let parts = vec![
            ego_feats,
            plane(coverage.clone(), e, &device),
            plane(inside.clone(), e, &device),
            plane(start, e, &device),
        ];
        EgoStep {
            input: Tensor::cat(parts, 0).unsqueeze::<4>(),
            coverage,
            inside,
        }
    }

    /// Accumulates `step`'s coverage and returns its egocentric structure maps, `e * e`
    /// each: observed-so-far coverage, inside the world, the start marker. (What
    /// [`FlightMap::observe`] does besides the features; the few-shot policy calls it
    /// beside its [`MaskMap`].)
    pub fn observe_structure(&mut self, step: &StepGeometry) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
        accumulate(&mut self.coverage, &step.observed);
        (
            step.to_ego.sample_plane(&self.coverage),
            step.to_ego.coverage(),
            step.to_ego.sample_plane(&self.start),
        )
    }
}

impl Stage1 {
    /// How these networks perceive.
    pub fn perception(&self) -> Pvn2Grounding {
        if self.grounding.is_some() {
            Pvn2Grounding::FewShot
        } else {
            Pvn2Grounding::None
        }
    }

    /// The visitation logits at every step of an episode: its observations, its geometry,
    /// and the instruction's word ids.
    pub fn forward(
        &self,
        cfg: &Stage1Config,
        obs: &Stage1Observations,
        geo: &EpisodeGeometry,
        start_pose: [f32; 6],
        words: &[usize],
    ) -> VisitationLogits {
        self.forward_all(cfg, obs, geo, start_pose, words).logits
    }

    /// [`Stage1::forward`] with what the auxiliary losses read.
    pub fn forward_all(
        &self,
        cfg: &Stage1Config,
        obs: &Stage1Observations,
        geo: &EpisodeGeometry,
        start_pose: [f32; 6],
        words: &[usize],
    ) -> Stage1Outputs {
        match obs {
            Stage1Observations::Frames(frames) => {
                self.forward_frames(cfg, frames.clone(), geo, start_pose, words)
            }
            Stage1Observations::Grounded {
                planes,
                structure,
                positions,
            } => {
                let device = planes.device();
                let text = self.text.forward(&[words.to_vec()], &device);
                let t = planes.dims()[0];
                let input =
                    self.grounded_input(planes.clone(), structure.clone(), words, positions);
                self.plan_all(input, Tensor::cat(vec![text.clone(); t.max(1)], 0), text)
            }
        }
    }

    /// The visitation logits of LingUNet inputs `[b, c + 3, e, e]` (features, coverage,
    /// inside, start) under sentence embeddings `[b, embedding]`: the grounding map, when on,
    /// joins the input first. What a flying policy calls at each step.
    pub fn plan(&self, input: Tensor<4>, texts: Tensor<2>) -> VisitationLogits {
        self.plan_with_grounding(input, texts).0
    }

    fn plan_with_grounding(
        &self,
        input: Tensor<4>,
        texts: Tensor<2>,
    ) -> (VisitationLogits, Option<Tensor<4>>) {
        let [_, c3, _, _] = input.dims();
        let features = input.clone().narrow(1, 0, c3.saturating_sub(3));
        match self.aux.grounding_map(features, texts.clone()) {
            Some(g) => (
                self.lingunet
                    .forward(Tensor::cat(vec![input, g.clone()], 1), texts),
                Some(g),
            ),
            None => (self.lingunet.forward(input, texts), None),
        }
    }

    /// [`Stage1::plan`] of one flight's steps, keeping the auxiliary losses' inputs (`text`:
    /// the flight's one sentence embedding).
    fn plan_all(&self, input: Tensor<4>, texts: Tensor<2>, text: Tensor<2>) -> Stage1Outputs {
        let [_, c3, _, _] = input.dims();
        let features = input.clone().narrow(1, 0, c3.saturating_sub(3));
        let (logits, grounding) = self.plan_with_grounding(input, texts);
        Stage1Outputs {
            logits,
            features,
            grounding,
            text,
        }
    }

    /// LingUNet's input `[t, channels + 3, e, e]` of the few-shot Stage 1: the perceived
    /// maps of `planes` `[t, K + 1, e, e]` under the contexts of the placeholder text's
    /// `words` at `positions`, then `structure` `[t, 3, e, e]` (coverage, inside, start).
    /// Zero maps when these networks are not few-shot.
    pub fn grounded_input(
        &self,
        planes: Tensor<4>,
        structure: Tensor<4>,
        words: &[usize],
        positions: &[usize],
    ) -> Tensor<4> {
        let device = planes.device();
        let [t, _, e, _] = planes.dims();
        let maps = match &self.grounding {
            Some(head) => head.maps(planes, head.context.forward(words, positions, &device)),
            None => Tensor::zeros([t, 1, e, e], &device),
        };
        Tensor::cat(vec![maps, structure], 1)
    }

    fn forward_frames(
        &self,
        cfg: &Stage1Config,
        frames: Tensor<4>,
        geo: &EpisodeGeometry,
        start_pose: [f32; 6],
        words: &[usize],
    ) -> Stage1Outputs {
        let device = frames.device();
        let Some(net) = &self.features else {
            let t = frames.dims()[0];
            let e = cfg.ego_cells;
            return Stage1Outputs {
                logits: VisitationLogits {
                    trajectory: Tensor::zeros([t, e * e + 1], &device),
                    goal: Tensor::zeros([t, e * e + 1], &device),
                },
                features: Tensor::zeros([t, cfg.feature_channels, e, e], &device),
                grounding: None,
                text: Tensor::zeros([1, cfg.embedding], &device),
            };
        };
        let feats = net.forward(frames);
        let [t, c, h, w] = feats.dims();
        let mut map = FlightMap::new(cfg, geo.global, start_pose);
        let inputs: Vec<Tensor<4>> = geo
            .steps
            .iter()
            .enumerate()
            .take(t)
            .map(|(i, step)| {
                let frame = feats.clone().narrow(0, i, 1).reshape([c, h, w]);
                map.observe(frame, step).input
            })
            .collect();
        let text = self.text.forward(&[words.to_vec()], &device);
        let texts = Tensor::cat(vec![text.clone(); inputs.len().max(1)], 0);
        self.plan_all(Tensor::cat(inputs, 0), texts, text)
    }
}

/// What Stage 1 sees of an episode's steps.
#[derive(Debug, Clone)]
// One per example, never in bulk: boxing the larger variant would buy nothing.
#[allow(clippy::large_enum_variant)]
pub enum Stage1Observations {
    /// The frames `[steps, 3, h, w]` in [0, 1] (plain PVN2).
    Frames(Tensor<4>),
    /// Grounded reference masks, already on each step's egocentric map (few-shot PVN2).
    Grounded {
        /// `[steps, K + 1, e, e]`: the K references' accumulated masks, then all objects'.
        planes: Tensor<4>,
        /// `[steps, 3, e, e]`: observed-so-far coverage, inside the world, start marker.
        structure: Tensor<4>,
        /// Token positions of the placeholders in the instruction's words.
        positions: Vec<usize>,
    },
}

/// An episode's inputs, ready for [`Stage1::forward`].
pub struct Stage1Example {
    /// What Stage 1 sees.
    pub observations: Stage1Observations,
    /// The geometry.
    pub geometry: EpisodeGeometry,
    /// Word ids of the instruction.
    pub words: Vec<usize>,
    /// The pose of the first frame (where the start wedge lies).
    pub start_pose: [f32; 6],
    /// Trajectory labels.
    pub trajectory: Tensor<2>,
    /// Goal labels.
    pub goal: Tensor<2>,
    /// The auxiliary losses' labels (empty for a few-shot example).
    pub aux: AuxLabels,
}

impl Stage1Example {
    /// The example of `ep` on `device`.
    pub fn new(
        cfg: &Stage1Config,
        ep: &OracleEpisode,
        vocab: &Vocabulary,
        vision: &VisionConfig,
        device: &Device,
    ) -> Self {
        let size = ImageSize {
            width: vision.intrinsics.width as usize,
            height: vision.intrinsics.height as usize,
        };
        let images: Vec<&[u8]> = ep.steps.iter().map(|s| s.rgb.as_slice()).collect();
        let geometry = EpisodeGeometry::new(cfg, ep, vision);
        let (trajectory, goal) = geometry.labels(ep, device);
        let aux = AuxLabels::new(ep, &geometry, class_count());
        Self {
            observations: Stage1Observations::Frames(rgb_batch(&images, size, device)),
            geometry,
            words: vocab.encode(&ep.instruction),
            start_pose: ep.steps.first().map(|s| s.pose).unwrap_or_default(),
            trajectory,
            goal,
            aux,
        }
    }

    /// The few-shot example of `ep`, grounded as `g` ([`super::few_shot::ground_episodes`]):
    /// its masks accumulated and moved to each step's egocentric map here, once.
    pub fn grounded(
        cfg: &Stage1Config,
        ep: &OracleEpisode,
        g: &GroundedEpisode,
        vocab: &Vocabulary,
        vision: &VisionConfig,
        device: &Device,
    ) -> Self {
        let geometry = EpisodeGeometry::new(cfg, ep, vision);
        let (trajectory, goal) = geometry.labels(ep, device);
        let planes = g.references + 1;
        let mut masks = MaskMap::new(planes, geometry.global.cells);
        let ego: Vec<Vec<f32>> = geometry
            .steps
            .iter()
            .zip(&g.masks)
            .map(|(step, m)| masks.observe(m, step))
            .collect();
        let t = ego.len();
        let e = cfg.ego_cells;
        let mut structure = Vec::with_capacity(t * 3 * e * e);
        for (step, cov) in geometry.steps.iter().zip(&geometry.coverage).take(t) {
            structure.extend(step.to_ego.sample_plane(cov));
            structure.extend(step.to_ego.coverage());
            structure.extend(step.to_ego.sample_plane(&geometry.start));
        }
        let (words, positions) = encode_placeholders(vocab, &g.text);
        Self {
            observations: Stage1Observations::Grounded {
                planes: planes_tensor(&ego, planes, e, device),
                structure: Tensor::from_data(TensorData::new(structure, [t, 3, e, e]), device),
                positions,
            },
            geometry,
            words,
            start_pose: ep.steps.first().map(|s| s.pose).unwrap_or_default(),
            trajectory: trajectory.narrow(0, 0, t),
            goal: goal.narrow(0, 0, t),
            aux: AuxLabels::default(),
        }
    }
}

/// Stage 1's visitation loss on one example: trajectory plus goal soft cross-entropy, nats
/// per step.
pub fn stage1_loss(model: &Stage1, cfg: &Stage1Config, ex: &Stage1Example) -> Tensor<1> {
    let out = model.forward(
        cfg,
        &ex.observations,
        &ex.geometry,
        ex.start_pose,
        &ex.words,
    );
    soft_cross_entropy(out.trajectory, ex.trajectory.clone())
        + soft_cross_entropy(out.goal, ex.goal.clone())
}

/// What training minimises on one example: [`stage1_loss`] plus the weighted auxiliary
/// losses ([`super::auxiliary`]).
pub fn stage1_training_loss(model: &Stage1, cfg: &Stage1Config, ex: &Stage1Example) -> Tensor<1> {
    let out = model.forward_all(
        cfg,
        &ex.observations,
        &ex.geometry,
        ex.start_pose,
        &ex.words,
    );
    let visitation = soft_cross_entropy(out.logits.trajectory, ex.trajectory.clone())
        + soft_cross_entropy(out.logits.goal, ex.goal.clone());
    visitation
        + aux_loss(
            &model.aux,
            &cfg.aux,
            out.features,
            out.grounding,
            out.text,
            &ex.aux,
        )
}

/// Stage 1 under training (on an autodiff device).
pub struct Stage1Trainer {
    /// The networks.
    pub model: Stage1,
    optim: ModuleOptimizer,
    /// Optimizer steps taken.
    pub step: u64,
    /// Sizes.
    pub cfg: Stage1Config,
}

impl Stage1Trainer {
    /// Fresh networks for a vocabulary of `vocabulary` ids, seeded by `seed`.
    pub fn new(cfg: &Stage1Config, vocabulary: usize, seed: u64, device: &Device) -> Self {
        Self::with_grounding(cfg, Pvn2Grounding::None, vocabulary, seed, device)
    }

    /// Fresh networks perceiving through `grounding`.
    pub fn with_grounding(
        cfg: &Stage1Config,
        grounding: Pvn2Grounding,
        vocabulary: usize,
        seed: u64,
        device: &Device,
    ) -> Self {
        let ad = device.clone().autodiff();
        Self {
            model: crate::seeded_init::seeded(&ad, seed ^ 0x57a9e1, |d| {
                cfg.init_with(grounding, vocabulary, d)
            }),
            optim: AdamConfig::new().init(),
            step: 0,
            cfg: cfg.clone(),
        }
    }

    /// One Adam step on `ex` (built on this trainer's autodiff device); returns the loss.
    pub fn train_step(
        &mut self,
        ex: &Stage1Example,
        learning_rate: f64,
    ) -> Result<f32, LearnError> {
        let loss = stage1_training_loss(&self.model, &self.cfg, ex);
        let value = to_vec(loss.clone())?.first().copied().unwrap_or(f32::NAN);
        let grads = GradientsParams::from_grads(loss.backward(), &self.model);
        self.model = self.optim.step(learning_rate, self.model.clone(), grads);
        self.step += 1;
        Ok(value)
    }

    /// The networks for inference (on the plain device).
    pub fn inference(&self) -> Stage1 {
        self.model.valid()
    }

    /// Saves a resumable checkpoint at `dir`: the networks, the optimizer state, the step,
    /// the vocabulary (metadata `vocabulary`) and `metadata`'s entries.
    pub fn save(
        &self,
        dir: &std::path::Path,
        vocab: &Vocabulary,
        metadata: serde_json::Value,
    ) -> Result<(), LearnError> {
        let mut ck = CheckpointConfig::new(Architecture::of(&self.cfg)?, self.step);
        let mut meta = serde_json::json!({
            "vocabulary": vocab.words,
            "grounding": self.model.perception().as_str(),
        });
        if let (Some(m), serde_json::Value::Object(extra)) = (meta.as_object_mut(), metadata) {
            m.extend(extra);
        }
        ck.metadata = meta;
        let optim = checkpoint::optimizer_bytes(&self.optim, dir)?;
        checkpoint::save(dir, &ck, &self.model, Some(optim))
    }

    /// Resumes from checkpoint `dir` (weights with parameter ids, optimizer state, step).
    pub fn resume(
        dir: &std::path::Path,
        cfg: &Stage1Config,
        vocabulary: usize,
        seed: u64,
        device: &Device,
    ) -> Result<Self, LearnError> {
        Self::resume_with(dir, cfg, Pvn2Grounding::None, vocabulary, seed, device)
    }

    /// [`Stage1Trainer::resume`] of networks perceiving through `grounding`.
    pub fn resume_with(
        dir: &std::path::Path,
        cfg: &Stage1Config,
        grounding: Pvn2Grounding,
        vocabulary: usize,
        seed: u64,
        device: &Device,
    ) -> Result<Self, LearnError> {
        let ck = checkpoint::load_config(dir)?;
        if !ck.model.is(cfg) {
            return Err(LearnError::Checkpoint {
                path: dir.display().to_string(),
                problem: "was trained with another stage1 config".into(),
            });
        }
        if checkpoint_grounding(&ck.metadata) != grounding {
            return Err(LearnError::Checkpoint {
                path: dir.display().to_string(),
                problem: format!("was not trained with grounding {}", grounding.as_str()),
            });
        }
        let mut t = Self::with_grounding(cfg, grounding, vocabulary, seed, device);
        t.model = checkpoint::load_weights(dir, t.model, true)?;
        t.optim = checkpoint::load_adam(dir)?;
        t.step = ck.step;
        Ok(t)
    }
}

/// How a Stage 1 checkpoint's networks perceive (metadata `grounding`; checkpoints from
/// before few-shot PVN2 have none and are plain).
fn checkpoint_grounding(metadata: &serde_json::Value) -> Pvn2Grounding {
    metadata
        .get("grounding")
        .and_then(|v| serde_json::from_value(v.clone()).ok())
        .unwrap_or_default()
}

/// Loads Stage 1 and its vocabulary from checkpoint `dir` onto `device`.
pub fn load_stage1(
    dir: &std::path::Path,
    device: &Device,
) -> Result<(Stage1Config, Stage1, Vocabulary, u64), LearnError> {
    let ck = checkpoint::load_config(dir)?;
    let Some(cfg) = ck.model.config::<Stage1Config>() else {
        return Err(LearnError::Checkpoint {
            path: dir.display().to_string(),
            problem: "is not a PVN2 Stage 1 checkpoint".into(),
        });
    };
    let words: Vec<String> = ck
        .metadata
        .get("vocabulary")
        .and_then(|v| serde_json::from_value(v.clone()).ok())
        .ok_or_else(|| LearnError::Checkpoint {
            path: dir.display().to_string(),
            problem: "has no vocabulary in its metadata".into(),
        })?;
    let vocab = Vocabulary::from_words(words);
    let grounding = checkpoint_grounding(&ck.metadata);
    let model =
        checkpoint::load_weights(dir, cfg.init_with(grounding, vocab.len(), device), false)?;
    Ok((cfg, model, vocab, ck.step))
}

/// Mean Stage 1 loss over `examples` (nats per step, trajectory plus goal).
pub fn held_out_loss(
    model: &Stage1,
    cfg: &Stage1Config,
    examples: &[Stage1Example],
) -> Result<f64, LearnError> {
    let mut total = 0.0;
    for ex in examples {
        total += f64::from(
            to_vec(stage1_loss(model, cfg, ex))?
                .first()
                .copied()
                .unwrap_or(f32::NAN),
        );
    }
    Ok(total / examples.len().max(1) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use aviary_sim::math::DVec2;

    #[test]
    fn every_frame_counts_the_ground_under_the_drone_as_observed() {
        let vision = VisionConfig::default();
        let pose = [1.0f32, 2.35, 0.7, 0.0, 0.0, 0.0];
        let under = |cfg: &Stage1Config| {
            let global = global_grid(cfg, [0.0, 0.0], [4.7, 4.7]);
            let step = StepGeometry::new(cfg, &global, pose, &vision);
            let (r, c) = global
                .cell_of(DVec2::new(1.0, 2.35))
                .unwrap_or_else(|| panic!("the drone is on the map"));
            (
                step.observed[r * global.cells + c],
                step.plan.coverage()[r * global.cells + c],
            )
        };
        let every = Stage1Config::default();
        assert_eq!(every.near_field, NearField::EveryFrame);
        // A level camera never images the ground under the drone...
        let (observed, imaged) = under(&every);
        assert_eq!(imaged, 0.0);
        // ...but with drif's per-frame wedge it counts as observed at every pose.
        assert_eq!(observed, 1.0);
        let start_only = Stage1Config {
            near_field: NearField::Start,
            ..Stage1Config::default()
        };
        assert_eq!(under(&start_only).0, 0.0);
    }

    /// The disc reaches behind the drone, where neither the camera nor drif's wedge sees:
    /// 0.6 m behind it is observed with a 5-cell disc and not with drif's 2 cells; a config
    /// written before the field existed reads as drif's.
    #[test]
    fn the_near_field_disc_covers_the_ground_behind_the_drone() -> Result<(), serde_json::Error> {
        let vision = VisionConfig::default();
        let pose = [2.35f32, 2.35, 0.7, 0.0, 0.0, 0.0];
        let behind = |cfg: &Stage1Config| {
            let global = global_grid(cfg, [0.0, 0.0], [4.7, 4.7]);
            let step = StepGeometry::new(cfg, &global, pose, &vision);
            let (r, c) = global
                .cell_of(DVec2::new(2.35 - 0.6, 2.35))
                .unwrap_or_else(|| panic!("the point is on the map"));
            step.observed[r * global.cells + c]
        };
        let drif = Stage1Config::default();
        assert_eq!(drif.near_field_disc_cells, 2.0);
        assert_eq!(behind(&drif), 0.0);
        let wide = Stage1Config {
            near_field_disc_cells: 5.0,
            ..Stage1Config::default()
        };
        assert_eq!(behind(&wide), 1.0);
        let mut old = serde_json::to_value(&wide)?;
        if let Some(o) = old.as_object_mut() {
            o.remove("near_field_disc_cells");
        }
        let read: Stage1Config = serde_json::from_value(old)?;
        assert_eq!(read.near_field_disc_cells, 2.0);
        assert!(
            Stage1Config {
                near_field_disc_cells: -1.0,
                ..Stage1Config::default()
            }
            .validate()
            .is_err_and(|e| e.field == "near_field_disc_cells")
        );
        Ok(())
    }

    /// Behind the drone nothing is observed: drif's label puts that part of the path
    /// outside, the whole-path label keeps it on the map (and the goal label is masked
    /// either way).
    #[test]
    fn the_whole_path_label_keeps_the_unseen_part_of_the_path() {
        let global = MapGrid::global(DVec2::ZERO, 4.7, 32);
        let ego = MapGrid::egocentric(&global, 64, DVec2::new(2.35, 2.35), 0.0);
        // The path turns back behind the drone, which has seen only the cells ahead of it.
        let path = [[2.35, 2.35], [2.95, 2.35], [1.2, 2.35]];
        let coverage: Vec<f32> = (0..ego.len())
            .map(|i| if i % 64 >= 32 { 1.0 } else { 0.0 })
            .collect();
        let drif = Stage1Config::default();
        assert_eq!(drif.trajectory_label, TrajectoryLabel::Observed);
        let observed = drif.trajectory_target(&ego, &path, &coverage);
        assert!(observed.outside > 0.3, "{}", observed.outside);
        let whole = Stage1Config {
            trajectory_label: TrajectoryLabel::WholePath,
            ..Stage1Config::default()
        };
        let all = whole.trajectory_target(&ego, &path, &coverage);
        assert!(all.outside < 1e-5, "{}", all.outside);
        assert!((all.total() - 1.0).abs() < 1e-4);
    }
}
