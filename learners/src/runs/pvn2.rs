//! `aviary train pvn2`: a whole PVN2 run in resumable stages under one output directory
//! (the shared machinery of [`crate::pipeline`]).
//!
//! ```text
//! <out>/
//!   config.json                  the run's configuration (a rerun must pass the same one)
//!   data/train-NNNN.safetensors  oracle flights, one shard per rendered batch (oracle_data.rs)
//!   data/held-out-NNNN...        held-out flights (other layouts and instructions)
//!   vocabulary.json              the training instructions' words, by id
//!   stage1/step-N/               resumable Stage 1 checkpoints (vocabulary in the metadata)
//!   stage2/                      the behaviour-cloned control network
//!   baseline.json                the instruction-blind average baseline's action sequence
//!   report.json, report.md       Stage 1 quality and the closed-loop evaluation
//! ```

use std::path::Path;
use std::time::Instant;

use aviary_proto::world::StartHeading;
use aviary_sim::episode::Episode;
use aviary_sim::episode::Task;
use aviary_sim::episode::vision::{BatchImagePolicy, ImageEpisodes};
use aviary_sim::instructions::InstructionSet;
use aviary_sim::quadrotor::QuadrotorParams;
use aviary_sim::render::Renderer;
use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::activation::softmax;
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use crate::LearnError;
use crate::checkpoint::{self, Architecture, CheckpointConfig};
use crate::pipeline::{Progress, RunDir, StepCheckpoints, check_cancelled, write_atomic};
use crate::tensors::to_vec;

use crate::pvn::baseline::AverageBaseline;
use crate::pvn::config::{Pvn2Method, Pvn2TrainConfig, Stage2Inputs};
use crate::pvn::control::{ControlInput, ControlNet, bc_loss, bc_targets};
pub use crate::pvn::eval::{EVAL_SEED_BASE, eval_set, eval_set_with};
use crate::pvn::eval::{EvalReport, EvalSet, OraclePolicy, evaluate};
use crate::pvn::few_shot::{FewShotGrounder, GroundedEpisode, Pvn2Grounding};
use crate::pvn::few_shot_run::{
    FewShotSummary, GroundedFlights, ground_flights, grounding_models, models_dir, run_grounder,
};
use crate::pvn::oracle_data::{
    OracleEpisode, decode_shard, encode_shard, oracle_specs_in, record_oracle,
    record_oracle_episodes,
};
use crate::pvn::policy::{MapSource, Pvn2Networks, Pvn2Policy, VisitationTrace};
use crate::pvn::stage1::{
    EpisodeGeometry, Stage1, Stage1Config, Stage1Example, Stage1Trainer, held_out_loss, load_stage1,
};
use crate::pvn::stage2_dagger::{fly_and_relabel, fly_student_and_relabel};
use crate::pvn::visitation::visitation_emd_m;
use crate::sureal::concurrent::{SurealReport, run_sureal};
use crate::text::Vocabulary;

/// Quantile points per distribution in Stage 1's EMD.
const EMD_POINTS: usize = 32;

/// Stage 1 on the held-out flights.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Stage1Quality {
    /// Optimizer steps taken.
    pub steps: u64,
    /// Held-out frames.
    pub frames: usize,
    /// Trajectory plus goal soft cross-entropy, nats per frame.
    pub held_out_loss_nats: f64,
    /// The same for the uniform distribution (`2 ln(cells + 1)`): the loss of knowing nothing.
    pub uniform_loss_nats: f64,
    /// Mean EMD between the predicted and the true trajectory distribution (over the map),
    /// metres.
    pub trajectory_emd_m: f64,
    /// Mean EMD between the predicted and the true goal distribution, metres.
    pub goal_emd_m: f64,
}

/// Stage 2's behaviour cloning.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Stage2Quality {
    /// Optimizer steps.
    pub steps: u64,
    /// Recorded steps it learned from.
    pub samples: usize,
    /// BC loss on the held-out flights before training.
    pub held_out_loss_before: f64,
    /// BC loss on the held-out flights after training.
    pub held_out_loss: f64,
}

/// What a finished run reports (`<out>/report.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Pvn2Report {
    /// Oracle training flights.
    pub train_episodes: usize,
    /// Of those, the ones where the oracle stopped at the goal.
    pub oracle_train_successes: usize,
    /// Held-out flights.
    pub held_out_episodes: usize,
    /// Words in the vocabulary (the unknown word included).
    pub vocabulary: usize,
    /// Stage 1 on the held-out flights.
    pub stage1: Stage1Quality,
    /// Stage 2's behaviour cloning.
    pub stage2: Stage2Quality,
    /// The trained policy in closed loop on held-out generated instructions.
    pub eval: EvalReport,
    /// The carrot oracle on the same episodes (the upper bound).
    pub oracle: Option<EvalReport>,
    /// The instruction-blind average baseline on the same episodes.
    pub baseline: Option<EvalReport>,
    /// SuReAL after the supervised stages (`"method": "sureal"`); the evaluation then flies
    /// its networks.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sureal: Option<SurealReport>,
    /// What a few-shot run (`"grounding": "few-shot"`) grounded against.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grounding: Option<FewShotSummary>,
    /// The same policies on the random-heading task (`eval.random_heading`), when the main
    /// evaluation's task is not already that one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub random_heading: Option<TaskEvaluations>,
    /// Wall time of this invocation, seconds (a resumed run counts only its own part).
    pub seconds: f64,
}

impl Pvn2Report {
    /// `report.md`.
    pub fn markdown(&self) -> String {
        let s = &self.stage1;
        let mut out = format!(
            "# PVN2 run\n\n{} oracle training flights ({} reached the goal), {} held out, {} words.\n\n\
             Stage 1 after {} steps on {} held-out frames: loss {:.3} nats (uniform {:.3}), \
             trajectory EMD {:.3} m, goal EMD {:.3} m.\n\n\
             Stage 2 (PVN2-BC, {} steps on {} samples): held-out loss {:.3} -> {:.3}.\n\n",
            self.train_episodes,
            self.oracle_train_successes,
            self.held_out_episodes,
            self.vocabulary,
            s.steps,
            s.frames,
            s.held_out_loss_nats,
            s.uniform_loss_nats,
            s.trajectory_emd_m,
            s.goal_emd_m,
            self.stage2.steps,
            self.stage2.samples,
            self.stage2.held_out_loss_before,
            self.stage2.held_out_loss,
        );
        if let Some(r) = &self.sureal {
            let last = r.rl.last();
            out.push_str(&format!(
                "SuReAL: {} RL iterations ({}), {} supervised steps, {} Stage 1 publications,                  {} visited episodes added to {} oracle ones; last RL return {:.3}, success {:.1}%,                  {:.0} s.\n\n",
                r.rl.len(),
                r.cores,
                r.supervised_steps,
                r.published,
                r.visited_episodes,
                r.oracle_episodes,
                last.map_or(f64::NAN, |l| l.mean_return),
                100.0 * last.map_or(f64::NAN, |l| l.success),
                r.seconds,
            ));
        }
        let random = self.random_heading.as_ref();
        for r in [
            Some(&self.eval),
            self.oracle.as_ref(),
            self.baseline.as_ref(),
            random.map(|t| &t.eval),
            random.and_then(|t| t.oracle.as_ref()),
            random.and_then(|t| t.baseline.as_ref()),
        ]
        .into_iter()
        .flatten()
        {
            out.push_str(&r.markdown());
            out.push('\n');
        }
        out
    }
}

/// The closed-loop reports of one start-heading task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskEvaluations {
    /// The trained policy.
    pub eval: EvalReport,
    /// The carrot oracle.
    pub oracle: Option<EvalReport>,
    /// The instruction-blind average baseline.
    pub baseline: Option<EvalReport>,
}

fn data_err(path: &Path, e: impl std::fmt::Display) -> LearnError {
    LearnError::Data {
        path: path.display().to_string(),
        problem: e.to_string(),
    }
}

/// Which of the two recorded splits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Split {
    Train,
    HeldOut,
}

impl Split {
    fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::HeldOut => "held-out",
        }
    }
}

/// Records (or reads back) one split of oracle flights, one shard per batch.
fn oracle_split(
    run: &RunDir,
    cfg: &Pvn2TrainConfig,
    file: Option<&InstructionSet>,
    split: Split,
    renderer: &mut Renderer,
    progress: &mut dyn Progress,
) -> Result<Vec<OracleEpisode>, LearnError> {
    let (n, base, offset) = match split {
        Split::Train => (cfg.data.episodes, cfg.seed.wrapping_mul(1_000_000), 0),
        Split::HeldOut => (
            cfg.data.held_out,
            cfg.seed.wrapping_mul(1_000_000) + 500_000,
            cfg.data.episodes,
        ),
    };
    let dir = run.path("data");
    std::fs::create_dir_all(&dir).map_err(|e| data_err(&dir, e))?;
    let (w, h) = (
        cfg.vision.intrinsics.width as usize,
        cfg.vision.intrinsics.height as usize,
    );
    let batch = cfg.data.batch;
    let mut out = Vec::with_capacity(n);
    for b in 0..n.div_ceil(batch) {
        let path = dir.join(format!("{}-{b:04}.safetensors", split.name()));
        let range = b * batch..((b + 1) * batch).min(n);
        if path.exists() {
            let bytes = std::fs::read(&path).map_err(|e| data_err(&path, e))?;
            out.extend(decode_shard(&bytes).map_err(|e| data_err(&path, e))?);
            continue;
        }
        check_cancelled(progress)?;
        let episodes = match file {
            None => record_oracle(
                renderer,
                &oracle_specs_in(
                    cfg.world,
                    cfg.data.landmarks,
                    cfg.data.start_heading,
                    base + range.start as u64,
                    range.len(),
                ),
                &cfg.vision,
            )?,
            Some(set) => {
                let eps = file_episodes(set, offset + range.start..offset + range.end)?;
                let segments: Vec<usize> = eps.iter().map(|(_, k)| *k).collect();
                let eps = ImageEpisodes::from_episodes(
                    eps.into_iter().map(|(e, _)| e).collect(),
                    cfg.vision.clone(),
                );
                let mut recorded = record_oracle_episodes(renderer, eps)?;
                for (r, k) in recorded.iter_mut().zip(segments) {
                    r.segments = k;
                }
                recorded
            }
        };
        let bytes = encode_shard(&episodes, w, h).map_err(|e| data_err(&path, e))?;
        write_atomic(&path, &bytes)?;
        out.extend(episodes);
        progress.update(
            out.len() as u64,
            &format!("{} {} flights", out.len(), split.name()),
        );
    }
    Ok(out)
}

/// Episodes `range` of an instruction file, with their segment counts.
fn file_episodes(
    set: &InstructionSet,
    range: std::ops::Range<usize>,
) -> Result<Vec<(Episode, usize)>, LearnError> {
    let sim = |e: aviary_sim::SimError| LearnError::Sim(e.to_string());
    set.instructions
        .get(range.clone())
        .ok_or_else(|| {
            LearnError::Invalid(aviary_proto::FieldError::new(
                "data.instructions",
                format!(
                    "the file has {} instructions; data.episodes + data.held_out needs {}",
                    set.instructions.len(),
                    range.end
                ),
            ))
        })?
        .iter()
        .zip(range)
        .map(|(r, i)| {
            let spec = aviary_proto::EpisodeSpec::new(
                aviary_proto::WorldSpec::preset(r.world),
                i as u64,
                aviary_proto::PolicySpec::Expert,
            );
            let task = Task::arena(r.arena().map_err(sim)?, r.instruction());
            let ep = Episode::with_task(&spec, task, QuadrotorParams::default()).map_err(sim)?;
            Ok((ep, r.segments.len().max(1)))
        })
        .collect()
}

/// A deterministic visiting order of `n` flights for epoch `epoch`.
fn epoch_order(seed: u64, epoch: u64, n: usize) -> Vec<usize> {
    let mix = |mut z: u64| {
        z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    };
    let mut idx: Vec<usize> = (0..n).collect();
    idx.sort_by_key(|&i| mix(seed ^ mix(epoch ^ mix(i as u64))));
    idx
}

/// Stage 1's quality on held-out examples.
pub fn stage1_quality(
    model: &Stage1,
    cfg: &Stage1Config,
    examples: &[Stage1Example],
    steps: u64,
) -> Result<Stage1Quality, LearnError> {
    let loss = held_out_loss(model, cfg, examples)?;
    let (mut frames, mut t_emd, mut g_emd, mut nt, mut ng) = (0, 0.0, 0.0, 0, 0);
    let k = cfg.ego_cells * cfg.ego_cells;
    for ex in examples {
        let out = model.forward(
            cfg,
            &ex.observations,
            &ex.geometry,
            ex.start_pose,
            &ex.words,
        );
        let pt = to_vec(softmax(out.trajectory, 1))?;
        let pg = to_vec(softmax(out.goal, 1))?;
        let lt = to_vec(ex.trajectory.clone())?;
        let lg = to_vec(ex.goal.clone())?;
        for (i, step) in ex.geometry.steps.iter().enumerate() {
            let row = |v: &[f32]| v[i * (k + 1)..i * (k + 1) + k].to_vec();
            if let Some(d) = visitation_emd_m(&step.ego, &row(&pt), &row(&lt), EMD_POINTS) {
                t_emd += d;
                nt += 1;
            }
            if let Some(d) = visitation_emd_m(&step.ego, &row(&pg), &row(&lg), EMD_POINTS) {
                g_emd += d;
                ng += 1;
            }
            frames += 1;
        }
    }
    Ok(Stage1Quality {
        steps,
        frames,
        held_out_loss_nats: loss,
        uniform_loss_nats: 2.0 * ((k + 1) as f64).ln(),
        trajectory_emd_m: t_emd / nt.max(1) as f64,
        goal_emd_m: g_emd / ng.max(1) as f64,
    })
}

/// Whether Stage 2's behaviour cloning learns from flight `ep`: it has steps, and it reached
/// the goal unless `stage2_training.successful_only` is off.
fn learns_from(cfg: &Pvn2TrainConfig, ep: &OracleEpisode) -> bool {
    !ep.steps.is_empty() && (ep.success || !cfg.stage2_training.successful_only)
}

/// Stage 2's inputs and targets for recorded flights, from the oracle's visitation labels:
/// `(visitation, structure, outside, actions)` rows of 512, 512 and 2 values and 3 targets.
struct ControlRows {
    visitation: Vec<f32>,
    structure: Vec<f32>,
    outside: Vec<f32>,
    actions: Vec<[f32; 3]>,
}

impl ControlRows {
    fn new(cfg: &Pvn2TrainConfig, eps: &[OracleEpisode]) -> Result<Self, LearnError> {
        let device = Device::flex();
        let mut rows = Self {
            visitation: vec![],
            structure: vec![],
            outside: vec![],
            actions: vec![],
        };
        for ep in eps.iter().filter(|e| learns_from(cfg, e)) {
            rows.push_flight(cfg, ep, &device)?;
        }
        Ok(rows)
    }

    /// Rows of Stage 2's own flights on ground-truth maps, every visited state labelled by
    /// the oracle (failed flights included: their states are what DAgger is for).
    fn visited(cfg: &Pvn2TrainConfig, eps: &[OracleEpisode]) -> Result<Self, LearnError> {
        let device = Device::flex();
        let mut rows = Self {
            visitation: vec![],
            structure: vec![],
            outside: vec![],
            actions: vec![],
        };
        for ep in eps.iter().filter(|e| !e.steps.is_empty()) {
            rows.push_flight(cfg, ep, &device)?;
        }
        Ok(rows)
    }

    /// Appends `other`'s rows.
    fn extend(&mut self, other: Self) {
        self.visitation.extend(other.visitation);
        self.structure.extend(other.structure);
        self.outside.extend(other.outside);
        self.actions.extend(other.actions);
    }

    /// Appends the inputs of flight `ep` on its ground-truth maps, and its actions.
    fn push_flight(
        &mut self,
        cfg: &Pvn2TrainConfig,
        ep: &OracleEpisode,
        device: &Device,
    ) -> Result<(), LearnError> {
        let geo = EpisodeGeometry::new(&cfg.stage1, ep, &cfg.vision);
        let (t, g) = geo.labels(ep, device);
        let (c, i) = geo.ego_structure(device);
        let x = ControlInput::from_distributions(t, g, c, i, cfg.stage1.ego_cells);
        self.push(x, ep)
    }

    /// Appends one flight's inputs and the oracle's actions.
    fn push(&mut self, x: ControlInput, ep: &OracleEpisode) -> Result<(), LearnError> {
        let actions: Vec<[f32; 3]> = ep.steps.iter().map(|s| s.action).collect();
        self.push_actions(x, &actions)
    }

    /// Appends a batch of inputs, one row per action of `actions`.
    fn push_actions(&mut self, x: ControlInput, actions: &[[f32; 3]]) -> Result<(), LearnError> {
        self.visitation.extend(to_vec(x.visitation)?);
        self.structure.extend(to_vec(x.structure)?);
        self.outside.extend(to_vec(x.outside)?);
        self.actions.extend_from_slice(actions);
        Ok(())
    }

    /// Rows from Stage 1's predictions on the flights instead of the labels.
    fn predicted(
        model: &Stage1,
        cfg: &Pvn2TrainConfig,
        eps: &[OracleEpisode],
        grounded: Option<&[GroundedEpisode]>,
        vocab: &Vocabulary,
    ) -> Result<Self, LearnError> {
        let device = Device::flex();
        let mut rows = Self {
            visitation: vec![],
            structure: vec![],
            outside: vec![],
            actions: vec![],
        };
        for (k, ep) in eps.iter().enumerate().filter(|(_, e)| learns_from(cfg, e)) {
            let g = grounded.and_then(|g| g.get(k));
            let ex = example(cfg, ep, g, vocab, &device);
            let logits = model.forward(
                &cfg.stage1,
                &ex.observations,
                &ex.geometry,
                ex.start_pose,
                &ex.words,
            );
            let (c, i) = ex.geometry.ego_structure(&device);
            rows.push(
                ControlInput::from_stage1(&logits, c, i, cfg.stage1.ego_cells),
                ep,
            )?;
        }
        Ok(rows)
    }

    fn len(&self) -> usize {
        self.actions.len()
    }

    fn batch(&self, idx: &[usize], device: &Device) -> (ControlInput, Tensor<2>) {
        use crate::pvn::control::CROP;
        let m = 2 * CROP * CROP;
        let pick = |v: &[f32], w: usize| -> Vec<f32> {
            idx.iter()
                .flat_map(|&i| v[i * w..(i + 1) * w].iter().copied())
                .collect()
        };
        let b = idx.len();
        let t4 = |v: Vec<f32>| Tensor::from_data(TensorData::new(v, [b, 2, CROP, CROP]), device);
        let x = ControlInput {
            visitation: t4(pick(&self.visitation, m)),
            structure: t4(pick(&self.structure, m)),
            outside: Tensor::from_data(TensorData::new(pick(&self.outside, 2), [b, 2]), device),
        };
        let actions: Vec<[f32; 3]> = idx.iter().map(|&i| self.actions[i]).collect();
        (x, bc_targets(&actions, device))
    }

    fn loss(&self, net: &ControlNet, device: &Device) -> Result<f64, LearnError> {
        if self.len() == 0 {
            return Ok(f64::NAN);
        }
        let idx: Vec<usize> = (0..self.len()).collect();
        let (x, y) = self.batch(&idx, device);
        Ok(f64::from(
            to_vec(bc_loss(&net.forward(&x), y))?
                .first()
                .copied()
                .unwrap_or(f32::NAN),
        ))
    }
}

/// The training layouts Stage 2 DAgger round `round` flies: `dagger_flights` of them, split
/// evenly over `dagger_start_headings` (the training seeds, round after round further on).
fn dagger_specs(cfg: &Pvn2TrainConfig, round: usize) -> Vec<aviary_proto::EpisodeSpec> {
    let s2 = &cfg.stage2_training;
    let headings: &[StartHeading] = if s2.dagger_start_headings.is_empty() {
        std::slice::from_ref(&cfg.data.start_heading)
    } else {
        &s2.dagger_start_headings
    };
    let n = s2.dagger_flights;
    let mut specs = Vec::with_capacity(n);
    for (k, &heading) in headings.iter().enumerate() {
        let share = n * (k + 1) / headings.len() - n * k / headings.len();
        let first = (round * n + n * k / headings.len()) % cfg.data.episodes.max(1);
        specs.extend(oracle_specs_in(
            cfg.world,
            cfg.data.landmarks,
            heading,
            cfg.seed.wrapping_mul(1_000_000) + first as u64,
            share,
        ));
    }
    specs
}

/// Behaviour cloning's optimizer and sampling state across Stage 2's phases (the oracle's
/// flights, then each DAgger round's aggregate).
struct BehaviourCloning {
    optim: ModuleOptimizer,
    rng: u64,
    step: usize,
    learning_rate: f64,
    batch: usize,
}

impl BehaviourCloning {
    /// `n` Adam steps on mini-batches drawn (with replacement) from `rows`.
    fn steps(
        &mut self,
        mut net: ControlNet,
        rows: &ControlRows,
        n: usize,
        ad: &Device,
        progress: &mut dyn Progress,
    ) -> Result<ControlNet, LearnError> {
        for _ in 0..n {
            check_cancelled(progress)?;
            let idx: Vec<usize> = (0..self.batch.min(rows.len()))
                .map(|_| {
                    self.rng ^= self.rng << 13;
                    self.rng ^= self.rng >> 7;
                    self.rng ^= self.rng << 17;
                    (self.rng % rows.len().max(1) as u64) as usize
                })
                .collect();
            if idx.is_empty() {
                break;
            }
            self.step += 1;
            let (x, y) = rows.batch(&idx, ad);
            let loss = bc_loss(&net.forward(&x), y);
            if self.step.is_multiple_of(50) {
                let l = f64::from(to_vec(loss.clone())?.first().copied().unwrap_or(f32::NAN));
                progress.update(self.step as u64, &format!("BC loss {l:.3}"));
                progress.metric("stage2/bc_loss", self.step as u64, l);
            }
            let grads = GradientsParams::from_grads(loss.backward(), &net);
            net = self.optim.step(self.learning_rate, net, grads);
        }
        Ok(net)
    }
}

/// Stage 1's example of flight `ep`: grounded (few-shot) when `g` is given.
fn example(
    cfg: &Pvn2TrainConfig,
    ep: &OracleEpisode,
    g: Option<&GroundedEpisode>,
    vocab: &Vocabulary,
    device: &Device,
) -> Stage1Example {
    match g {
        Some(g) => Stage1Example::grounded(&cfg.stage1, ep, g, vocab, &cfg.vision, device),
        None => Stage1Example::new(&cfg.stage1, ep, vocab, &cfg.vision, device),
    }
}

/// Loads the control network of checkpoint `dir`.
pub fn load_control(dir: &Path, device: &Device) -> Result<ControlNet, LearnError> {
    let ck = checkpoint::load_config(dir)?;
    if ck.model != Architecture::fixed(ControlNet::ARCHITECTURE) {
        return Err(LearnError::Checkpoint {
            path: dir.display().to_string(),
            problem: "is not a PVN2 control-network checkpoint".into(),
        });
    }
    checkpoint::load_weights(dir, ControlNet::new(device), false)
}

/// The configuration a run in `out` was started with.
pub fn read_config(out: &Path) -> Result<Pvn2TrainConfig, LearnError> {
    RunDir::existing(out)?.read_config()
}

/// The trained networks of run `out`: SuReAL's when the run has them, else its newest
/// Stage 1 and its Stage 2.
pub fn load_networks(
    out: &Path,
    device: &Device,
) -> Result<(Pvn2TrainConfig, Pvn2Networks), LearnError> {
    load_networks_with(out, None, device)
}

/// [`load_networks`]; a few-shot run's networks ground through `database` (the built-in
/// database, rendered, when `None`).
pub fn load_networks_with(
    out: &Path,
    database: Option<&aviary_sim::object_database::ObjectDatabase>,
    device: &Device,
) -> Result<(Pvn2TrainConfig, Pvn2Networks), LearnError> {
    load_networks_at(out, None, database, device)
}

/// [`load_networks_with`], flying the Stage 1 checkpoint `stage1` (a `stage1/step-N`
/// directory of the run) with the run's Stage 2 instead of the networks it finished with.
pub fn load_networks_at(
    out: &Path,
    stage1: Option<&Path>,
    database: Option<&aviary_sim::object_database::ObjectDatabase>,
    device: &Device,
) -> Result<(Pvn2TrainConfig, Pvn2Networks), LearnError> {
    let (cfg, mut nets) = match stage1 {
        None => load_trained(out, device)?,
        Some(dir) => {
            let cfg = read_config(out)?;
            let (s1cfg, stage1, vocab, _) = load_stage1(dir, device)?;
            let control = load_control(&out.join("stage2"), device)?;
            let nets = Pvn2Networks {
                cfg: s1cfg,
                stage1,
                control,
                vocab,
                grounder: None,
            };
            (cfg, nets)
        }
    };
    if cfg.grounding == Pvn2Grounding::FewShot {
        nets.grounder = Some(run_grounder(out, &cfg, database, device)?);
    }
    Ok((cfg, nets))
}

fn load_trained(
    out: &Path,
    device: &Device,
) -> Result<(Pvn2TrainConfig, Pvn2Networks), LearnError> {
    let cfg = read_config(out)?;
    let sureal = out.join("sureal");
    if sureal.join("config.json").exists() {
        let (s1cfg, stage1, vocab, _) = load_stage1(&sureal.join("stage1"), device)?;
        let control = load_control(&sureal.join("control"), device)?;
        return Ok((
            cfg,
            Pvn2Networks {
                cfg: s1cfg,
                stage1,
                control,
                vocab,
                grounder: None,
            },
        ));
    }
    let latest = StepCheckpoints::new(&out.join("stage1"))
        .latest()
        .ok_or_else(|| LearnError::Checkpoint {
            path: out.join("stage1").display().to_string(),
            problem: "has no Stage 1 checkpoint (train first)".into(),
        })?;
    let (s1cfg, stage1, vocab, _) = load_stage1(&latest, device)?;
    let control = load_control(&out.join("stage2"), device)?;
    Ok((
        cfg,
        Pvn2Networks {
            cfg: s1cfg,
            stage1,
            control,
            vocab,
            grounder: None,
        },
    ))
}

/// The average baseline of run `out`.
pub fn load_baseline(out: &Path) -> Result<AverageBaseline, LearnError> {
    let p = out.join("baseline.json");
    let text = std::fs::read_to_string(&p).map_err(|e| data_err(&p, e))?;
    serde_json::from_str(&text).map_err(|e| data_err(&p, e))
}

/// Which policy an evaluation flies.
#[derive(Debug, Clone, Copy)]
pub enum Pvn2EvalPolicy<'a> {
    /// The trained PVN2.
    Student(&'a Pvn2Networks),
    /// The carrot oracle (upper bound).
    Oracle,
    /// The trained Stage 2 flying on ground-truth visitation maps (Stage 2's upper bound).
    GroundTruthMaps(&'a Pvn2Networks),
    /// The instruction-blind average baseline.
    Baseline(&'a AverageBaseline),
}

impl Pvn2EvalPolicy<'_> {
    /// The policy's name in reports.
    pub fn label(&self) -> &'static str {
        match self {
            Pvn2EvalPolicy::Student(_) => "student",
            Pvn2EvalPolicy::Oracle => "oracle",
            Pvn2EvalPolicy::GroundTruthMaps(_) => "ground-truth-maps",
            Pvn2EvalPolicy::Baseline(_) => "baseline",
        }
    }
}

/// Flies `set` with `policy`; `progress` hears episodes done.
pub fn evaluate_policy(
    cfg: &Pvn2TrainConfig,
    renderer: &mut Renderer,
    set: &EvalSet,
    policy: Pvn2EvalPolicy<'_>,
    device: &Device,
    progress: &mut dyn FnMut(usize),
) -> Result<EvalReport, LearnError> {
    type Boxed = Box<dyn BatchImagePolicy>;
    let mut make = |n: usize| -> Result<Boxed, LearnError> {
        Ok(match policy {
            Pvn2EvalPolicy::Student(nets) => Box::new(Pvn2Policy::new(
                nets.clone(),
                cfg.vision.clone(),
                cfg.policy.stop_threshold,
                device.clone(),
                n,
                false,
            )),
            Pvn2EvalPolicy::GroundTruthMaps(nets) => Box::new(
                Pvn2Policy::new(
                    nets.clone(),
                    cfg.vision.clone(),
                    cfg.policy.stop_threshold,
                    device.clone(),
                    n,
                    false,
                )
                .with_source(MapSource::GroundTruth),
            ),
            Pvn2EvalPolicy::Oracle => Box::new(OraclePolicy::new(n)),
            Pvn2EvalPolicy::Baseline(b) => Box::new(b.clone()),
        })
    };
    evaluate(
        renderer,
        set,
        &cfg.vision,
        cfg.eval.batch,
        policy.label(),
        &mut make,
        progress,
    )
}

/// Flies the trained PVN2 on the first `n` evaluation episodes, recording its predicted
/// distributions: each episode's record (what jobs log) and its visitation trace.
pub fn record_student_episodes(
    cfg: &Pvn2TrainConfig,
    nets: &Pvn2Networks,
    n: usize,
    device: &Device,
) -> Result<Vec<(aviary_proto::EpisodeRecord, VisitationTrace)>, LearnError> {
    let mut renderer = Renderer::new().map_err(|e| LearnError::Sim(e.to_string()))?;
    let cases = eval_set(cfg, n).cases(0..n)?;
    let episodes: Vec<Episode> = cases.into_iter().map(|c| c.episode).collect();
    let mut policy = Pvn2Policy::new(
        nets.clone(),
        cfg.vision.clone(),
        cfg.policy.stop_threshold,
        device.clone(),
        episodes.len(),
        true,
    );
    let flown = crate::pvn::eval::fly(&mut renderer, episodes, &cfg.vision, &mut policy)?;
    Ok(flown
        .iter()
        .zip(policy.traces())
        .filter_map(|(e, t)| Some((e.record(), t?)))
        .collect())
}

/// The recorded flights of a run.
struct Flights {
    /// Training flights with at least one step.
    train: Vec<OracleEpisode>,
    /// Held-out flights.
    held: Vec<OracleEpisode>,
    /// Training flights where the oracle stopped at the goal (all recorded ones).
    oracle_successes: usize,
    /// Both splits grounded (few-shot runs).
    grounded: Option<GroundedFlights>,
}

impl Flights {
    /// The grounding of training flight `i` (few-shot runs).
    fn grounded_train(&self, i: usize) -> Option<&GroundedEpisode> {
        self.grounded.as_ref().and_then(|g| g.train.get(i))
    }
}

/// Step 1: the oracle flights (recorded once, read back on a rerun).
fn record_flights(
    run: &RunDir,
    cfg: &Pvn2TrainConfig,
    renderer: &mut Renderer,
    progress: &mut dyn Progress,
) -> Result<Flights, LearnError> {
    let file = match &cfg.data.instructions {
        Some(p) => Some(InstructionSet::load(p).map_err(|e| {
            LearnError::Invalid(aviary_proto::FieldError::new(
                "data.instructions",
                e.to_string(),
            ))
        })?),
        None => None,
    };
    progress.stage(
        "oracle flights",
        (cfg.data.episodes + cfg.data.held_out) as u64,
    );
    let mut split = |s| oracle_split(run, cfg, file.as_ref(), s, renderer, progress);
    let (train, held) = (split(Split::Train)?, split(Split::HeldOut)?);
    let oracle_successes = train.iter().filter(|e| e.success).count();
    progress.log(&format!(
        "oracle: {oracle_successes}/{} training flights stopped at the goal, {} steps; {} held out",
        train.len(),
        train.iter().map(|e| e.steps.len()).sum::<usize>(),
        held.len()
    ));
    Ok(Flights {
        train: train.into_iter().filter(|e| !e.steps.is_empty()).collect(),
        held,
        oracle_successes,
        grounded: None,
    })
}

/// Step 2: the vocabulary and the average baseline (cheap, deterministic from the data),
/// written beside the checkpoints.
fn vocabulary_and_baseline(
    run: &RunDir,
    cfg: &Pvn2TrainConfig,
    flights: &Flights,
) -> Result<(Vocabulary, AverageBaseline), LearnError> {
    let train = &flights.train;
    // A few-shot policy reads the placeholder texts: object words never enter it.
    let vocab = match &flights.grounded {
        Some(g) => Vocabulary::build(
            g.train.iter().map(|e| e.text.as_str()),
            cfg.data.min_word_count,
        ),
        None => Vocabulary::build(
            train.iter().map(|e| e.instruction.as_str()),
            cfg.data.min_word_count,
        ),
    };
    let baseline = AverageBaseline::fit(train);
    for (name, json) in [
        (
            "vocabulary.json",
            serde_json::to_string_pretty(&vocab.words),
        ),
        ("baseline.json", serde_json::to_string_pretty(&baseline)),
    ] {
        let path = run.path(name);
        let json = json.map_err(|e| data_err(&path, e))?;
        write_atomic(&path, json.as_bytes())?;
    }
    Ok((vocab, baseline))
}

/// Step 3: Stage 1, resumable step by step, and its quality on the held-out flights.
fn train_stage1(
    run: &RunDir,
    cfg: &Pvn2TrainConfig,
    flights: &Flights,
    vocab: &Vocabulary,
    device: &Device,
    progress: &mut dyn Progress,
) -> Result<(Stage1, Stage1Quality), LearnError> {
    let ad = device.clone().autodiff();
    let train = &flights.train;
    let held: Vec<Stage1Example> = flights
        .held
        .iter()
        .enumerate()
        .filter(|(_, e)| !e.steps.is_empty())
        .map(|(k, e)| {
            let g = flights.grounded.as_ref().and_then(|g| g.held.get(k));
            example(cfg, e, g, vocab, device)
        })
        .collect();
    let checkpoints = StepCheckpoints::new(&run.path("stage1"))
        .keeping_every(cfg.stage1_training.keep_every as u64);
    let mut trainer = match checkpoints.latest() {
        Some(dir) => {
            let t = Stage1Trainer::resume_with(
                &dir,
                &cfg.stage1,
                cfg.grounding,
                vocab.len(),
                cfg.seed,
                device,
            )?;
            progress.log(&format!("resuming Stage 1 at step {}", t.step));
            t
        }
        None => {
            Stage1Trainer::with_grounding(&cfg.stage1, cfg.grounding, vocab.len(), cfg.seed, device)
        }
    };
    let total = cfg.stage1_training.steps as u64;
    let save = |t: &Stage1Trainer, q: Option<&Stage1Quality>| {
        checkpoints.save(t.step, |dir| {
            t.save(dir, vocab, serde_json::json!({"quality": q}))
        })
    };
    if trainer.step < total && !train.is_empty() {
        progress.stage("stage 1", total);
        let mut order = Vec::new();
        let mut window = Vec::new();
        while trainer.step < total {
            if progress.cancelled() {
                save(&trainer, None)?;
                return Err(LearnError::Cancelled);
            }
            let n = train.len();
            let (epoch, i) = (trainer.step / n as u64, (trainer.step % n as u64) as usize);
            if i == 0 || order.len() != n {
                order = epoch_order(cfg.seed, epoch, n);
            }
            let k = order[i];
            let ex = example(cfg, &train[k], flights.grounded_train(k), vocab, &ad);
            let loss = trainer.train_step(&ex, cfg.stage1_training.learning_rate)?;
            window.push(f64::from(loss));
            if trainer.step.is_multiple_of(20) || trainer.step == total {
                let mean = window.iter().sum::<f64>() / window.len().max(1) as f64;
                window.clear();
                progress.update(trainer.step, &format!("loss {mean:.3} nats"));
                progress.metric("stage1/loss_nats", trainer.step, mean);
            }
            let v = cfg.stage1_training.validate_every as u64;
            if v > 0 && trainer.step.is_multiple_of(v) && trainer.step < total {
                let l = held_out_loss(&trainer.inference(), &cfg.stage1, &held)?;
                progress.metric("stage1/held_out_loss_nats", trainer.step, l);
            }
            if trainer
                .step
                .is_multiple_of(cfg.stage1_training.checkpoint_every as u64)
                && trainer.step < total
            {
                save(&trainer, None)?;
            }
        }
    }
    let stage1 = trainer.inference();
    // The final checkpoint carries the quality; a rerun reads it instead of measuring again.
    let stored = checkpoints
        .latest()
        .and_then(|d| checkpoint::load_config(&d).ok())
        .filter(|c| c.step == trainer.step)
        .and_then(|c| serde_json::from_value(c.metadata.get("quality")?.clone()).ok());
    let quality = match stored {
        Some(q) => q,
        None => {
            let q = stage1_quality(&stage1, &cfg.stage1, &held, trainer.step)?;
            save(&trainer, Some(&q))?;
            q
        }
    };
    progress.log(&format!(
        "stage 1: held-out loss {:.3} nats (uniform {:.3}), trajectory EMD {:.3} m, goal EMD {:.3} m",
        quality.held_out_loss_nats,
        quality.uniform_loss_nats,
        quality.trajectory_emd_m,
        quality.goal_emd_m
    ));
    for (name, v) in [
        ("stage1/held_out_loss_nats", quality.held_out_loss_nats),
        ("stage1/trajectory_emd_m", quality.trajectory_emd_m),
        ("stage1/goal_emd_m", quality.goal_emd_m),
    ] {
        progress.metric(name, trainer.step, v);
    }
    Ok((stage1, quality))
}

/// Step 4: Stage 2 by behaviour cloning (on the oracle's distributions, or Stage 1's), then
/// its DAgger rounds (on ground-truth maps, then with the whole student flying).
#[allow(clippy::too_many_arguments)]
fn train_stage2(
    run: &RunDir,
    cfg: &Pvn2TrainConfig,
    flights: &Flights,
    stage1: &Stage1,
    vocab: &Vocabulary,
    grounder: Option<&FewShotGrounder>,
    renderer: &mut Renderer,
    device: &Device,
    progress: &mut dyn Progress,
) -> Result<(ControlNet, Stage2Quality), LearnError> {
    let s2 = &cfg.stage2_training;
    let rounds = s2.dagger_rounds + s2.predicted_dagger_rounds;
    run.stage(
        "stage2",
        (s2.steps + rounds * s2.dagger_steps) as u64,
        progress,
        |dir| {
            let ck = checkpoint::load_config(dir)?;
            let q = ck
                .metadata
                .get("quality")
                .and_then(|v| serde_json::from_value(v.clone()).ok())
                .unwrap_or_default();
            Ok((load_control(dir, device)?, q))
        },
        |dir, progress| {
            let rows = |eps: (&[OracleEpisode], Option<&[GroundedEpisode]>)| match s2.inputs {
                Stage2Inputs::Oracle => ControlRows::new(cfg, eps.0),
                Stage2Inputs::Predicted => ControlRows::predicted(stage1, cfg, eps.0, eps.1, vocab),
            };
            let g = flights.grounded.as_ref();
            let (rows, held_rows) = (
                rows((&flights.train, g.map(|g| g.train.as_slice())))?,
                rows((&flights.held, g.map(|g| g.held.as_slice())))?,
            );
            let ad = device.clone().autodiff();
            let mut net = crate::seeded_init::seeded(&ad, cfg.seed ^ 0xc0a7, ControlNet::new);
            let before = held_rows.loss(&net.valid(), device)?;
            let mut bc = BehaviourCloning {
                optim: AdamConfig::new().init(),
                rng: cfg.seed ^ 0x5eed_c0a7,
                step: 0,
                learning_rate: s2.learning_rate,
                batch: s2.batch,
            };
            let mut rows = rows;
            net = bc.steps(net, &rows, s2.steps, &ad, progress)?;
            for round in 0..s2.dagger_rounds {
                let specs = dagger_specs(cfg, round);
                let flown = fly_and_relabel(
                    &cfg.stage1,
                    &cfg.vision,
                    &net.valid(),
                    &specs,
                    cfg.policy.stop_threshold,
                    device,
                )?;
                let reached = flown.iter().filter(|f| f.success).count();
                let visited = ControlRows::visited(cfg, &flown)?;
                progress.log(&format!(
                    "stage 2 DAgger round {}: {reached}/{} flights on ground-truth maps \
                     reached the goal; {} states relabelled by the oracle",
                    round + 1,
                    flown.len(),
                    visited.len()
                ));
                progress.metric(
                    "stage2/dagger_success",
                    (round + 1) as u64,
                    reached as f64 / flown.len().max(1) as f64,
                );
                rows.extend(visited);
                net = bc.steps(net, &rows, s2.dagger_steps, &ad, progress)?;
            }
            for round in 0..s2.predicted_dagger_rounds {
                let specs = dagger_specs(cfg, s2.dagger_rounds + round);
                let nets = Pvn2Networks {
                    cfg: cfg.stage1.clone(),
                    stage1: stage1.clone(),
                    control: net.valid(),
                    vocab: vocab.clone(),
                    grounder: grounder.cloned(),
                };
                let flown = fly_student_and_relabel(
                    renderer,
                    &nets,
                    &cfg.vision,
                    &specs,
                    cfg.policy.stop_threshold,
                    cfg.eval.batch,
                    device,
                )?;
                let before = rows.len();
                for (x, actions) in flown.steps {
                    rows.push_actions(x, &actions)?;
                }
                progress.log(&format!(
                    "stage 2 DAgger round {} on predicted maps: {}/{} student flights reached \
                     the goal; {} states relabelled by the oracle",
                    round + 1,
                    flown.reached,
                    flown.flights,
                    rows.len() - before
                ));
                progress.metric(
                    "stage2/predicted_dagger_success",
                    (round + 1) as u64,
                    flown.reached as f64 / flown.flights.max(1) as f64,
                );
                net = bc.steps(net, &rows, s2.dagger_steps, &ad, progress)?;
            }
            let net = net.valid();
            let q = Stage2Quality {
                steps: bc.step as u64,
                samples: rows.len(),
                held_out_loss_before: before,
                held_out_loss: held_rows.loss(&net, device)?,
            };
            let mut ck =
                CheckpointConfig::new(Architecture::fixed(ControlNet::ARCHITECTURE), q.steps);
            ck.metadata = serde_json::json!({ "quality": q });
            checkpoint::save(dir, &ck, &net, None)?;
            progress.log(&format!(
                "stage 2: held-out BC loss {:.3} -> {:.3} on {} samples",
                q.held_out_loss_before, q.held_out_loss, q.samples
            ));
            Ok((net, q))
        },
    )
}

/// Step 4b (`"method": "sureal"`): SuReAL from the supervised start (Stage 1's newest
/// checkpoint with its optimizer state, the behaviour-cloned Stage 2), on the training
/// flights. Saved as `sureal/stage1`, `sureal/control` and `sureal/report.json`; the stage is
/// finished when `sureal/config.json` exists. While it runs, both learners and the grown
/// dataset are kept in `sureal/state/`, so an interrupted SuReAL stage continues from there.
fn train_sureal(
    run: &RunDir,
    cfg: &Pvn2TrainConfig,
    flights: &Flights,
    vocab: &Vocabulary,
    control: ControlNet,
    device: &Device,
    progress: &mut dyn Progress,
) -> Result<(Stage1, ControlNet, SurealReport), LearnError> {
    run.stage(
        "sureal",
        cfg.sureal.rl_iterations as u64,
        progress,
        |dir| {
            let (_, stage1, _, _) = load_stage1(&dir.join("stage1"), device)?;
            let control = load_control(&dir.join("control"), device)?;
            let p = dir.join("report.json");
            let text = std::fs::read_to_string(&p).map_err(|e| data_err(&p, e))?;
            let report = serde_json::from_str(&text).map_err(|e| data_err(&p, e))?;
            Ok((stage1, control, report))
        },
        |dir, progress| {
            let trainer = match StepCheckpoints::new(&run.path("stage1")).latest() {
                Some(latest) => {
                    Stage1Trainer::resume(&latest, &cfg.stage1, vocab.len(), cfg.seed, device)?
                }
                None => Stage1Trainer::new(&cfg.stage1, vocab.len(), cfg.seed, device),
            };
            let mut sureal = cfg.sureal.clone();
            sureal.rl.world = cfg.world;
            let out = run_sureal(
                &sureal,
                trainer,
                vocab,
                control,
                flights.train.clone(),
                &cfg.vision,
                Some(&dir.join("state")),
                device,
                progress,
            )?;
            std::fs::create_dir_all(dir).map_err(|e| data_err(dir, e))?;
            out.stage1
                .save(&dir.join("stage1"), vocab, serde_json::json!({}))?;
            let control = out.rl.control();
            let ck = CheckpointConfig::new(
                Architecture::fixed(ControlNet::ARCHITECTURE),
                out.rl.iterations(),
            );
            checkpoint::save(&dir.join("control"), &ck, &control, None)?;
            let report = serde_json::to_vec_pretty(&out.report).map_err(|e| data_err(dir, e))?;
            write_atomic(&dir.join("report.json"), &report)?;
            let marker = serde_json::to_vec_pretty(&sureal).map_err(|e| data_err(dir, e))?;
            write_atomic(&dir.join("config.json"), &marker)?;
            progress.log(&format!(
                "SuReAL: {} RL iterations, {} supervised steps, {} visited episodes added",
                out.report.rl.len(),
                out.report.supervised_steps,
                out.report.visited_episodes
            ));
            Ok((out.stage1.inference(), control, out.report))
        },
    )
}

/// Step 5: the closed-loop evaluation of the student (and the references) on the run's
/// held-out generated instructions of the task `heading`.
fn evaluate_all(
    cfg: &Pvn2TrainConfig,
    heading: StartHeading,
    nets: &Pvn2Networks,
    baseline: &AverageBaseline,
    renderer: &mut Renderer,
    device: &Device,
    progress: &mut dyn Progress,
) -> Result<TaskEvaluations, LearnError> {
    let set = eval_set_with(cfg, cfg.eval.episodes, heading);
    let mut policies = vec![Pvn2EvalPolicy::Student(nets)];
    if cfg.eval.references {
        policies.extend([Pvn2EvalPolicy::Oracle, Pvn2EvalPolicy::Baseline(baseline)]);
    }
    // The main task's stage keeps the name clients know; the extra task's says which it is.
    let stage = if heading == cfg.eval.start_heading {
        "evaluation".to_string()
    } else {
        format!("evaluation ({} heading)", heading.as_str())
    };
    progress.stage(&stage, (policies.len() * set.len()) as u64);
    let mut reports = Vec::with_capacity(policies.len());
    for (i, policy) in policies.into_iter().enumerate() {
        check_cancelled(progress)?;
        let base = (i * set.len()) as u64;
        let r = evaluate_policy(cfg, renderer, &set, policy, device, &mut |k| {
            progress.update(base + k as u64, policy.label());
        })?;
        progress.log(&format!(
            "{} ({}): success {:.1}% on {} episodes, EMD {:.3} m",
            r.policy,
            heading.as_str(),
            100.0 * r.all.success_rate,
            r.all.episodes,
            r.all.emd_m
        ));
        reports.push(r);
    }
    let mut reports = reports.into_iter();
    let eval = reports
        .next()
        .ok_or_else(|| LearnError::Sim("no evaluation was flown".into()))?;
    Ok(TaskEvaluations {
        eval,
        oracle: reports.next(),
        baseline: reports.next(),
    })
}

/// Runs (or resumes) a whole PVN2 training run into `out`.
pub fn train_pvn2(
    cfg: &Pvn2TrainConfig,
    out: &Path,
    device: &Device,
    progress: &mut dyn Progress,
) -> Result<Pvn2Report, LearnError> {
    train_pvn2_from(cfg, out, None, device, progress)
}

/// [`train_pvn2`], first taking over the oracle flights and Stage 1 checkpoint of the
/// finished run in `start` (see [`crate::pvn::start_from`]): Stage 1 continues from that step
/// (to `cfg.stage1_training.steps`), then Stage 2 and the method's stages run as usual.
pub fn train_pvn2_from(
    cfg: &Pvn2TrainConfig,
    out: &Path,
    start: Option<&Path>,
    device: &Device,
    progress: &mut dyn Progress,
) -> Result<Pvn2Report, LearnError> {
    cfg.validate()?;
    let t0 = Instant::now();
    let run = RunDir::open(out, cfg)?;
    // A finished run is read back, not flown again: its report is written after every
    // stage, and re-flying its evaluation (1,200 episodes at the defaults) would only repeat
    // it. `aviary eval pvn2` and `pvn2-eval` jobs evaluate a finished run anew.
    if let Some(report) = run.finished_report::<Pvn2Report>() {
        progress.log("the run has finished: its report is read back");
        return Ok(report);
    }
    if let Some(start) = start {
        let rec = crate::pvn::start_from::seed_run(&run, cfg, start)?;
        progress.log(&format!(
            "started from {} (its oracle flights and Stage 1 at step {})",
            rec.from, rec.stage1_step
        ));
    }
    let mut renderer = Renderer::new().map_err(|e| LearnError::Sim(e.to_string()))?;
    let mut flights = record_flights(&run, cfg, &mut renderer, progress)?;
    let grounder = match cfg.grounding {
        Pvn2Grounding::None => None,
        Pvn2Grounding::FewShot => {
            let models = grounding_models(&run, out, cfg, &mut renderer, device, progress)?;
            let database = crate::grounding::built_in_database(&mut renderer)?;
            let grounder = FewShotGrounder::new(models, &database, device)?;
            flights.grounded = Some(ground_flights(
                &grounder,
                &models_dir(out, cfg),
                database.len(),
                &flights.train,
                &flights.held,
                device,
                progress,
            )?);
            Some(grounder)
        }
    };
    let (vocab, baseline) = vocabulary_and_baseline(&run, cfg, &flights)?;
    let (stage1, quality) = train_stage1(&run, cfg, &flights, &vocab, device, progress)?;
    let (control, stage2) = train_stage2(
        &run,
        cfg,
        &flights,
        &stage1,
        &vocab,
        grounder.as_ref(),
        &mut renderer,
        device,
        progress,
    )?;
    let (stage1, control, sureal) = match cfg.method {
        Pvn2Method::Supervised => (stage1, control, None),
        Pvn2Method::Sureal => {
            let (s1, c, r) = train_sureal(&run, cfg, &flights, &vocab, control, device, progress)?;
            (s1, c, Some(r))
        }
    };
    let nets = Pvn2Networks {
        cfg: cfg.stage1.clone(),
        stage1,
        control,
        vocab,
        grounder,
    };
    let main = evaluate_all(
        cfg,
        cfg.eval.start_heading,
        &nets,
        &baseline,
        &mut renderer,
        device,
        progress,
    )?;
    let random_heading =
        if cfg.eval.random_heading && cfg.eval.start_heading != StartHeading::Random {
            Some(evaluate_all(
                cfg,
                StartHeading::Random,
                &nets,
                &baseline,
                &mut renderer,
                device,
                progress,
            )?)
        } else {
            None
        };
    let report = Pvn2Report {
        train_episodes: flights.train.len(),
        oracle_train_successes: flights.oracle_successes,
        held_out_episodes: flights.held.len(),
        vocabulary: nets.vocab.len(),
        stage1: quality,
        stage2,
        eval: main.eval,
        oracle: main.oracle,
        baseline: main.baseline,
        sureal,
        grounding: flights.grounded.map(|g| g.summary),
        random_heading,
        seconds: t0.elapsed().as_secs_f64(),
    };
    run.write_report(&report, &report.markdown())?;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The toy preset's networks on a handful of flights, with SuReAL after the supervised
    /// stages: the report carries SuReAL's, its networks are the ones `load_networks` reads
    /// back, a rerun of the finished run reads its report back, and one without the report
    /// resumes without training.
    #[test]
    fn a_sureal_run_trains_saves_and_resumes() -> Result<(), LearnError> {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/jobs/pvn2-toy.json");
        let text = std::fs::read_to_string(&path).map_err(|e| data_err(&path, e))?;
        let spec: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| data_err(&path, e))?;
        let mut cfg: Pvn2TrainConfig =
            serde_json::from_value(spec["config"].clone()).map_err(|e| data_err(&path, e))?;
        cfg.data.episodes = 6;
        cfg.data.held_out = 2;
        cfg.stage1_training.steps = 4;
        cfg.stage2_training.steps = 4;
        cfg.eval.episodes = 2;
        cfg.eval.references = false;
        cfg.method = Pvn2Method::Sureal;
        cfg.sureal.rl.rollouts = 2;
        cfg.sureal.rl_iterations = 2;
        cfg.sureal.supervised_steps_per_epoch = 2;
        let out = std::env::temp_dir().join(format!("aviary-pvn2-sureal-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&out);
        let device = Device::flex();
        let report = train_pvn2(&cfg, &out, &device, &mut crate::pipeline::Silent)?;
        let sureal = report
            .sureal
            .clone()
            .ok_or(LearnError::Sim("no SuReAL report".into()))?;
        assert_eq!(sureal.rl.len(), 2);
        assert_eq!(sureal.oracle_episodes, report.train_episodes);
        assert!(report.markdown().contains("SuReAL: 2 RL iterations"));
        assert!(out.join("sureal/config.json").exists());
        let (_, nets) = load_networks(&out, &device)?;
        let saved = load_control(&out.join("sureal/control"), &device)?;
        let probe = |c: &ControlNet| -> Result<Vec<f32>, LearnError> {
            let x = ControlInput {
                visitation: Tensor::ones([1, 2, 16, 16], &device),
                structure: Tensor::zeros([1, 2, 16, 16], &device),
                outside: Tensor::zeros([1, 2], &device),
            };
            to_vec(c.value(&x))
        };
        assert_eq!(probe(&nets.control)?, probe(&saved)?);
        // A finished run is read back as it is.
        let again = train_pvn2(&cfg, &out, &device, &mut crate::pipeline::Silent)?;
        assert_eq!(again, report);
        // Killed after its stages but before its report, it resumes from the saved stages
        // (training nothing) and evaluates them to the same numbers.
        std::fs::remove_file(out.join("report.json"))
            .map_err(|e| LearnError::Sim(e.to_string()))?;
        let again = train_pvn2(&cfg, &out, &device, &mut crate::pipeline::Silent)?;
        assert_eq!(again.sureal, report.sureal);
        assert_eq!(again.eval, report.eval);
        let _ = std::fs::remove_dir_all(&out);
        Ok(())
    }

    #[test]
    fn every_epoch_visits_every_flight_once_in_a_seeded_order() {
        let a = epoch_order(3, 0, 50);
        let mut sorted = a.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..50).collect::<Vec<_>>());
        assert_eq!(a, epoch_order(3, 0, 50));
        assert_ne!(a, epoch_order(3, 1, 50));
    }
}
