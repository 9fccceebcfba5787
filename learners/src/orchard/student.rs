//! Imitation training of the waypoint classifier (ResNet8 on RGB + mask -> 1800 logits), with
//! mirror augmentation and resumable checkpoints.

use std::path::Path;

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::Device;
use rand::RngExt;

use crate::LearnError;
use crate::bins::{AXES, BINS, WAYPOINTS};
use crate::checkpoint::{self, Architecture, CheckpointConfig};
use crate::losses::binned_cross_entropy;
use crate::resnet8::ResNet8;

use super::config::StudentConfig;
use super::sample::{Sample, Waypoints, mirrored};
use crate::tensors::ImageSize;

use super::tensors::{label_batch, student_batch};
use crate::tensors::to_vec;

/// The student and its optimizer, between steps.
pub struct StudentTrainer {
    /// The network (autodiff device).
    pub model: ResNet8,
    optim: ModuleOptimizer,
    /// Optimizer steps taken.
    pub step: u64,
    cfg: StudentConfig,
    size: ImageSize,
    factor: usize,
    seed: u64,
    device: Device,
}

impl StudentTrainer {
    /// A fresh student on `device` (training runs on its autodiff twin) for samples of
    /// `size` pooled by `factor`.
    pub fn new(
        cfg: &StudentConfig,
        size: ImageSize,
        factor: usize,
        seed: u64,
        device: &Device,
    ) -> Self {
        let ad = device.clone().autodiff();
        Self {
            model: crate::seeded_init::seeded(&ad, seed ^ 0x5eed, |d| cfg.model.init(d)),
            optim: AdamConfig::new().init(),
            step: 0,
            cfg: cfg.clone(),
            size,
            factor,
            seed,
            device: ad,
        }
    }

    /// Resumes from checkpoint `dir` (weights with parameter ids, optimizer state, step).
    pub fn resume(
        dir: &Path,
        cfg: &StudentConfig,
        size: ImageSize,
        factor: usize,
        seed: u64,
        device: &Device,
    ) -> Result<Self, LearnError> {
        let ck = checkpoint::load_config(dir)?;
        if !ck.model.is(&cfg.model) {
            return Err(LearnError::Checkpoint {
                path: dir.display().to_string(),
                problem: "was trained with another student.model config".into(),
            });
        }
        let mut t = Self::new(cfg, size, factor, seed, device);
        t.model = checkpoint::load_weights(dir, t.model, true)?;
        t.optim = checkpoint::load_adam(dir)?;
        t.step = ck.step;
        Ok(t)
    }

    /// Saves a resumable checkpoint at `dir` with `metadata`.
    pub fn save(&self, dir: &Path, metadata: serde_json::Value) -> Result<(), LearnError> {
        let mut ck = CheckpointConfig::new(Architecture::of(&self.cfg.model)?, self.step);
        ck.bins = Some(self.cfg.bins.clone());
        ck.metadata = metadata;
        let optim = checkpoint::optimizer_bytes(&self.optim, dir)?;
        checkpoint::save(dir, &ck, &self.model, Some(optim))
    }

    /// One imitation step on a minibatch drawn from `data` (mirrored at random where the
    /// teacher had seen the fruit; exact masks), at the imitation schedule's rate for this
    /// step. Returns the loss when `report` is set.
    pub fn train_step(&mut self, data: &[Sample], report: bool) -> Result<Option<f32>, LearnError> {
        let rate = super::lr_schedule::half_cosine(
            self.cfg.learning_rate,
            self.cfg.final_learning_rate,
            self.step,
            self.cfg.steps as u64,
        );
        self.train_step_mixed(data, &[], 0.0, rate, report)
    }

    /// Like [`StudentTrainer::train_step`], drawing each sample from `extra` with probability
    /// `extra_fraction` (when it has any) and from `data` otherwise, at `learning_rate`:
    /// DAgger keeps the demonstrations' share of every batch fixed while its aggregate grows.
    pub fn train_step_mixed(
        &mut self,
        data: &[Sample],
        extra: &[Sample],
        extra_fraction: f64,
        learning_rate: f64,
        report: bool,
    ) -> Result<Option<f32>, LearnError> {
        if data.is_empty() {
            return Err(LearnError::Sim("no samples to train the student on".into()));
        }
        let mut rng = aviary_sim::rng::stream(self.seed.wrapping_add(self.step), 202);
        let batch: Vec<Sample> = (0..self.cfg.batch)
            .map(|_| {
                let from_extra =
                    !extra.is_empty() && rng.random_bool(extra_fraction.clamp(0.0, 1.0));
                let pool = if from_extra { extra } else { data };
                let s = &pool[rng.random_range(0..pool.len())];
                if self.cfg.mirror && s.seen && rng.random_bool(0.5) {
                    mirrored(s, self.size)
                } else {
                    s.clone()
                }
            })
            .collect();
        let rgbs: Vec<&[u8]> = batch.iter().map(|s| s.rgb.as_slice()).collect();
        let masks: Vec<&[u8]> = batch.iter().map(|s| s.mask.as_slice()).collect();
        let wps: Vec<&Waypoints> = batch.iter().map(|s| &s.waypoints).collect();
        let x = student_batch(&rgbs, &masks, self.size, self.factor, &self.device);
        let y = label_batch(&wps, &self.cfg.bins, &self.device);
        let loss = binned_cross_entropy(self.model.forward(x), y);
        let value = if report {
            to_vec(loss.clone())?.first().copied()
        } else {
            None
        };
        let grads = GradientsParams::from_grads(loss.backward(), &self.model);
        self.model = self.optim.step(learning_rate, self.model.clone(), grads);
        self.step += 1;
        Ok(value)
    }

    /// The network for inference on `device` (batch norm on running statistics).
    pub fn inference(&self) -> ResNet8 {
        self.model.valid()
    }
}

/// Held-out quality of a student: mean cross-entropy per (waypoint, axis) in nats (uniform
/// guessing is ln 100 = 4.61) and the mean position error of each waypoint, metres, using the
/// given masks (ground truth or the segmenter's).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HeldOut {
    /// Mean cross-entropy, nats.
    pub cross_entropy: f64,
    /// Mean Euclidean position error of waypoints 1, 2, 3 (+0.5, +1.0, +1.5 s), metres.
    pub waypoint_error_m: [f64; WAYPOINTS],
    /// Samples evaluated.
    pub samples: usize,
}

/// Evaluates `model` (inference mode) on `samples` of `size` with `masks`, pooled by
/// `factor`.
pub fn held_out(
    model: &ResNet8,
    samples: &[Sample],
    masks: &[Vec<u8>],
    cfg: &StudentConfig,
    size: ImageSize,
    factor: usize,
    device: &Device,
) -> Result<HeldOut, LearnError> {
    let (mut ce, mut err, mut n) = (0.0f64, [0.0f64; WAYPOINTS], 0usize);
    for (chunk, mchunk) in samples.chunks(64).zip(masks.chunks(64)) {
        let rgbs: Vec<&[u8]> = chunk.iter().map(|s| s.rgb.as_slice()).collect();
        let mrefs: Vec<&[u8]> = mchunk.iter().map(Vec::as_slice).collect();
        let logits = to_vec(model.forward(student_batch(&rgbs, &mrefs, size, factor, device)))?;
        for (s, row) in chunk.iter().zip(logits.chunks(WAYPOINTS * AXES * BINS)) {
            let labels = cfg.bins.encode(&super::sample::increments_of(&s.waypoints));
            for (k, &label) in labels.iter().enumerate() {
                let r = &row[k * BINS..(k + 1) * BINS];
                let m = r.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                let lse =
                    f64::from(m) + r.iter().map(|&v| f64::from(v - m).exp()).sum::<f64>().ln();
                ce += lse - f64::from(r[label]);
            }
            if let Some(pred) = cfg.bins.decode_logits(row) {
                for (w, p) in pred.iter().enumerate() {
                    let t = &s.waypoints[w];
                    let d = (p.dx - f64::from(t[0])).powi(2)
                        + (p.dy - f64::from(t[1])).powi(2)
                        + (p.dz - f64::from(t[2])).powi(2);
                    err[w] += d.sqrt();
                }
            }
            n += 1;
        }
    }
    let k = n.max(1) as f64;
    Ok(HeldOut {
        cross_entropy: ce / (k * (WAYPOINTS * AXES) as f64),
        waypoint_error_m: err.map(|e| e / k),
        samples: n,
    })
}
