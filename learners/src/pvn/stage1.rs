//! PVN2's Stage 1 (REFERENCE.md A, A2): frames -> feature net -> projection onto the global
//! map -> leaky integrator -> egocentric map at each step -> LingUNet under the instruction ->
//! trajectory- and goal-visitation distributions over the egocentric cells plus "outside".
//! Trained by soft cross-entropy against labels from the ground-truth path, masked by what the
//! drone has observed so far.

use aviary_sim::episode::vision::VisionConfig;
use aviary_sim::math::{DVec2, DVec3, quat_from_ypr};
use aviary_sim::render::Camera;
use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use aviary_proto::FieldError;

use crate::LearnError;
use crate::lingunet::{LingUNet, LingUNetConfig, VisitationLogits};
use crate::orchard::sample::ImageSize;
use crate::orchard::tensors::{rgb_batch, to_vec};

use super::feature_net::FeatureNet;
use super::integrator::{LeakyIntegrator, start_wedge};
use super::labels::{goal_label, trajectory_label};
use super::map::MapGrid;
use super::oracle_data::OracleEpisode;
use super::projection::{BilinearSampler, ProjectionPlan, map_transform};
use super::text::{TextEncoder, TextEncoderConfig, Vocabulary};
use super::visitation::{label_batch, soft_cross_entropy};

/// Sizes of Stage 1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Stage1Config {
    /// Feature channels per frame (drif: 32).
    pub feature_channels: usize,
    /// Cells across the global map (drif: 32 over the 4.7 m arena).
    pub global_cells: usize,
    /// Cells across the egocentric map, at the global map's scale (drif: 64).
    pub ego_cells: usize,
    /// The leaky integrator's rate (drif: 0.2).
    pub lambda: f32,
    /// The LingUNet; its input is the features plus 3 maps (coverage, inside the world, start).
    pub lingunet: LingUNetConfig,
    /// Word embedding and sentence embedding sizes (drif: 50, 50).
    pub embedding: usize,
}

impl Default for Stage1Config {
    fn default() -> Self {
        Self {
            feature_channels: 32,
            global_cells: 32,
            ego_cells: 64,
            lambda: 0.2,
            lingunet: LingUNetConfig::default(),
            embedding: 50,
        }
    }
}

impl Stage1Config {
    /// Checks that the parts fit together, naming the first bad field.
    pub fn validate(&self) -> Result<(), FieldError> {
        self.lingunet
            .validate()
            .map_err(|e| FieldError::new(format!("lingunet.{}", e.field), e.problem))?;
        if self.lingunet.input_channels != self.feature_channels + 3 {
            return Err(FieldError::new(
                "lingunet.input_channels",
                "must be feature_channels + 3",
            ));
        }
        if self.lingunet.size != self.ego_cells {
            return Err(FieldError::new("lingunet.size", "must equal ego_cells"));
        }
        if self.lingunet.text != self.embedding {
            return Err(FieldError::new("lingunet.text", "must equal embedding"));
        }
        if self.global_cells == 0 || self.feature_channels == 0 || self.embedding == 0 {
            return Err(FieldError::new("global_cells", "sizes must be at least 1"));
        }
        if !(self.lambda > 0.0 && self.lambda <= 1.0) {
            return Err(FieldError::new("lambda", "must be in (0, 1]"));
        }
        Ok(())
    }

    /// The networks, freshly initialised, for a vocabulary of `vocabulary` ids.
    pub fn init(&self, vocabulary: usize, device: &Device) -> Stage1 {
        Stage1 {
            features: FeatureNet::new(self.feature_channels, device),
            text: TextEncoderConfig {
                vocabulary: vocabulary.max(1),
                embedding: self.embedding,
                hidden: self.embedding,
            }
            .init(device),
            lingunet: self.lingunet.init(device),
        }
    }
}

/// Stage 1's networks.
#[derive(Module, Debug)]
pub struct Stage1 {
    /// Per-frame features.
    pub features: FeatureNet,
    /// The instruction encoder.
    pub text: TextEncoder,
    /// The map-to-distribution network.
    pub lingunet: LingUNet,
}

/// Where every step of an episode looks and how its maps line up (all CPU geometry).
#[derive(Debug, Clone)]
pub struct EpisodeGeometry {
    /// The global grid over the world.
    pub global: MapGrid,
    /// Per step: the egocentric grid, the frame's projection onto the global grid, and the
    /// global-to-egocentric resampling.
    pub steps: Vec<(MapGrid, ProjectionPlan, BilinearSampler)>,
    /// Accumulated coverage of the global map after each step (start wedge included).
    pub coverage: Vec<Vec<f32>>,
    /// The start marker on the global map (the start wedge).
    pub start: Vec<f32>,
}

impl EpisodeGeometry {
    /// The geometry of `ep`'s recorded steps under `vision`'s camera.
    pub fn new(cfg: &Stage1Config, ep: &OracleEpisode, vision: &VisionConfig) -> Self {
        let (lo, hi) = (ep.bounds_min, ep.bounds_max);
        let side = (hi[0] - lo[0]).max(hi[1] - lo[1]);
        let global = MapGrid::global(DVec2::new(lo[0], lo[1]), side, cfg.global_cells);
        let feature_size = (
            vision.intrinsics.width as usize / FeatureNet::DOWNSCALE,
            vision.intrinsics.height as usize / FeatureNet::DOWNSCALE,
        );
        let start_pose = ep.steps.first().map(|s| s.pose).unwrap_or_default();
        let start_xy = DVec2::new(f64::from(start_pose[0]), f64::from(start_pose[1]));
        let start = wedge(&global, start_xy, f64::from(start_pose[3]));
        let mut acc = start.clone();
        let mut steps = Vec::with_capacity(ep.steps.len());
        let mut coverage = Vec::with_capacity(ep.steps.len());
        for s in &ep.steps {
            let p = s.pose.map(f64::from);
            let camera = Camera::on_body(
                vision.intrinsics,
                &vision.mount,
                DVec3::new(p[0], p[1], p[2]),
                quat_from_ypr(p[3], p[4], p[5]),
            );
            let plan =
                ProjectionPlan::new(&global, &camera, feature_size, FeatureNet::DOWNSCALE as f64);
            for (a, c) in acc.iter_mut().zip(plan.coverage()) {
                *a = (*a + c).clamp(0.0, 1.0);
            }
            coverage.push(acc.clone());
            let ego = MapGrid::egocentric(&global, cfg.ego_cells, DVec2::new(p[0], p[1]), p[3]);
            let to_ego = map_transform(&global, &ego);
            steps.push((ego, plan, to_ego));
        }
        Self {
            global,
            steps,
            coverage,
            start,
        }
    }

    /// The trajectory and goal labels `[steps, ego_cells^2 + 1]` of each step, in its
    /// egocentric frame, masked by the coverage observed so far.
    pub fn labels(&self, ep: &OracleEpisode, device: &Device) -> (Tensor<2>, Tensor<2>) {
        let mut traj = Vec::with_capacity(self.steps.len());
        let mut goal = Vec::with_capacity(self.steps.len());
        for ((ego, _, to_ego), cov) in self.steps.iter().zip(&self.coverage) {
            let ego_cov = to_ego.sample_plane(cov);
            traj.push(trajectory_label(ego, &ep.path, &ego_cov));
            goal.push(goal_label(ego, &ep.path, &ego_cov));
        }
        (
            label_batch(&traj.iter().collect::<Vec<_>>(), device),
            label_batch(&goal.iter().collect::<Vec<_>>(), device),
        )
    }
}

fn wedge(grid: &MapGrid, position: DVec2, yaw: f64) -> Vec<f32> {
    let device = Device::flex();
    let t = start_wedge(grid, position, yaw, 43f64.to_radians(), 8.0, 2.0, &device);
    to_vec(t).unwrap_or_else(|_| vec![0.0; grid.len()])
}

fn plane(values: Vec<f32>, n: usize, device: &Device) -> Tensor<3> {
    Tensor::from_data(TensorData::new(values, [1, n, n]), device)
}

impl Stage1 {
    /// The visitation logits at every step of an episode: `frames` `[steps, 3, h, w]` in
    /// [0, 1], its geometry, and the instruction's word ids.
    pub fn forward(
        &self,
        frames: Tensor<4>,
        geo: &EpisodeGeometry,
        words: &[usize],
        lambda: f32,
    ) -> VisitationLogits {
        let device = frames.device();
        let feats = self.features.forward(frames);
        let [t, c, h, w] = feats.dims();
        let n = geo.global.cells;
        let mut map = Tensor::<3>::zeros([c, n, n], &device);
        let integrator = LeakyIntegrator { lambda };
        let mut inputs = Vec::with_capacity(t);
        for (i, (ego, plan, to_ego)) in geo.steps.iter().enumerate().take(t) {
            let frame = feats.clone().narrow(0, i, 1).reshape([c, h, w]);
            let obs = plan.sample_map(frame, n);
            let cov = Tensor::from_data(TensorData::new(plan.coverage(), [n, n]), &device);
            map = integrator.blend(map, obs, cov);
            let e = ego.cells;
            let ego_feats = to_ego.sample(map.clone()).reshape([c, e, e]);
            let extra = [
                to_ego.sample_plane(&geo.coverage[i]),
                to_ego.coverage(),
                to_ego.sample_plane(&geo.start),
            ];
            let mut parts = vec![ego_feats];
            parts.extend(extra.into_iter().map(|v| plane(v, e, &device)));
            inputs.push(Tensor::cat(parts, 0).unsqueeze::<4>());
        }
        let text = self.text.forward(&[words.to_vec()], &device);
        let texts = Tensor::cat(vec![text; inputs.len().max(1)], 0);
        self.lingunet.forward(Tensor::cat(inputs, 0), texts)
    }
}

/// An episode's inputs, ready for [`Stage1::forward`].
pub struct Stage1Example {
    /// The frames.
    pub frames: Tensor<4>,
    /// The geometry.
    pub geometry: EpisodeGeometry,
    /// Word ids of the instruction.
    pub words: Vec<usize>,
    /// Trajectory labels.
    pub trajectory: Tensor<2>,
    /// Goal labels.
    pub goal: Tensor<2>,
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
        Self {
            frames: rgb_batch(&images, size, device),
            geometry,
            words: vocab.encode(&ep.instruction),
            trajectory,
            goal,
        }
    }
}

impl EpisodeGeometry {
    /// Each step's egocentric coverage (observed so far) and inside-the-world maps,
    /// `[steps, cells, cells]` each.
    pub fn ego_structure(&self, device: &Device) -> (Tensor<3>, Tensor<3>) {
        let mut cov = Vec::new();
        let mut inside = Vec::new();
        let mut e = 1;
        for ((ego, _, to_ego), c) in self.steps.iter().zip(&self.coverage) {
            e = ego.cells;
            cov.extend(to_ego.sample_plane(c));
            inside.extend(to_ego.coverage());
        }
        let t = self.steps.len();
        (
            Tensor::from_data(TensorData::new(cov, [t, e, e]), device),
            Tensor::from_data(TensorData::new(inside, [t, e, e]), device),
        )
    }
}

/// Stage 1's loss on one example: trajectory plus goal soft cross-entropy, nats per step.
pub fn stage1_loss(model: &Stage1, ex: &Stage1Example, lambda: f32) -> Tensor<1> {
    let out = model.forward(ex.frames.clone(), &ex.geometry, &ex.words, lambda);
    soft_cross_entropy(out.trajectory, ex.trajectory.clone())
        + soft_cross_entropy(out.goal, ex.goal.clone())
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
        let ad = device.clone().autodiff();
        ad.seed(seed ^ 0x57a9e1);
        Self {
            model: cfg.init(vocabulary, &ad),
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
        let loss = stage1_loss(&self.model, ex, self.cfg.lambda);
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
}

/// Mean Stage 1 loss over `examples` (nats per step, trajectory plus goal).
pub fn held_out_loss(
    model: &Stage1,
    examples: &[Stage1Example],
    lambda: f32,
) -> Result<f64, LearnError> {
    let mut total = 0.0;
    for ex in examples {
        total += f64::from(
            to_vec(stage1_loss(model, ex, lambda))?
                .first()
                .copied()
                .unwrap_or(f32::NAN),
        );
    }
    Ok(total / examples.len().max(1) as f64)
}
