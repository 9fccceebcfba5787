//! Training and evaluating the grounding networks (`aviary train grounding`):
//!
//! 1. AR-composited frames of the training objects (`ar::generate` with the `seen` set:
//!    the catalogue and the training novel objects) with their exact masks;
//! 2. the objectness segmenter on those frames (landmark pixels vs the rest);
//! 3. the crop embedding on crops of every training object: rendered views
//!    (`render_crops`) and the objects cut out of the AR frames;
//! 4. the phrase embedding on the built-in database's phrases;
//! 5. evaluation on AR frames not trained on, of the training objects (`seen`) and of the
//!    held-out objects (`unseen`), with the database holding the built-in objects plus,
//!    for `unseen`, the held-out ones added as a user would (rendered crops and phrases, no
//!    retraining): proposal recall, mask IoU and alignment accuracy.

use std::path::Path;

use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use aviary_proto::world::LandmarkSet;
use aviary_proto::{FieldError, WorldKind};
use aviary_sim::object_database::ObjectDatabase;
use aviary_sim::object_database::builtin::{builtin_landmarks, database_phrases, landmark_entry};
use aviary_sim::object_database::crops::{crop_box, render_crops};
use aviary_sim::render::Renderer;
use aviary_sim::render::ar::{self, ArConfig, ArSample};
use aviary_sim::world::landmarks;
use aviary_sim::world::novel_objects::{is_held_out, novel_objects};

use super::crop_embedding::CropEmbedding;
use super::crop_embedding::{self, CropTraining};
use super::grounder::{EmbeddedDatabase, ground_frames};
use super::models::{CROP_DIR, GroundingModels, OBJECTNESS_DIR, PHRASE_DIR};
use super::phrase_embedding::PhraseEmbedding;
use super::phrase_embedding::{self, PhraseTraining};
use super::region_proposals::box_iou;
use crate::LearnError;
use crate::checkpoint::{self, Architecture, CheckpointConfig};
use crate::pipeline::{Progress, RunDir, check_cancelled};
use crate::segmenter::{MaskedFrame, SegmenterConfig, train_segmenter};
use crate::tensors::ImageSize;
use crate::unet::UNetConfig;

/// Fewest visible pixels for an object in an evaluation frame to be asked about (smaller
/// ones are a few pixels at the horizon, which no reference in an instruction would mean).
pub const MIN_VISIBLE_PIXELS: u32 = 60;

/// Box IoU at which a proposal counts as finding an object.
pub const HIT_IOU: f64 = 0.5;

/// `aviary train grounding` settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
#[schema(default)]
pub struct GroundingTrainConfig {
    /// Seed of the data, the initial weights and the batches.
    pub seed: u64,
    /// Arena family of the AR frames (`arena-cage` or `arena-large`).
    #[schema(schema_with = crate::schemas::arena_world_schema)]
    pub world: WorldKind,
    /// AR frames of the training objects to train on.
    #[schema(minimum = 4)]
    pub train_frames: usize,
    /// AR frames per evaluation split (seen and unseen objects).
    #[schema(minimum = 1)]
    pub eval_frames: usize,
    /// Rendered crops per training object (added to those cut from the AR frames).
    #[schema(minimum = 2)]
    pub crops_per_object: usize,
    /// The objectness segmenter and its training.
    pub segmenter: SegmenterConfig,
    /// Crop embedding steps.
    pub crop_steps: usize,
    /// Crop embedding learning rate.
    #[schema(exclusive_minimum = 0)]
    pub crop_learning_rate: f64,
    /// Phrase embedding steps.
    pub phrase_steps: usize,
    /// Phrase embedding learning rate.
    #[schema(exclusive_minimum = 0)]
    pub phrase_learning_rate: f64,
    /// Train the segmenter to leave a gap where two objects touch in the image (their
    /// boundary pixels are not objectness targets), so touching objects can become separate
    /// proposals instead of one component spanning both. Off by default: on these frames it
    /// measured worse (BENCHMARKS.md).
    pub separate_touching: bool,
}

impl Default for GroundingTrainConfig {
    fn default() -> Self {
        Self {
            seed: 1,
            world: WorldKind::ArenaCage,
            train_frames: 600,
            eval_frames: 100,
            crops_per_object: 8,
            segmenter: SegmenterConfig {
                model: UNetConfig {
                    input_channels: 3,
                    channels: [8, 16, 32],
                    height: 96,
                    width: 128,
                },
                steps: 600,
                batch: 16,
                learning_rate: 2e-3,
                dice_weight: 0.5,
            },
            crop_steps: 600,
            crop_learning_rate: 2e-3,
            phrase_steps: 300,
            phrase_learning_rate: 3e-3,
            separate_touching: false,
        }
    }
}

impl GroundingTrainConfig {
    /// Checks the settings, naming the first bad field.
    pub fn validate(&self) -> Result<(), FieldError> {
        if !matches!(self.world, WorldKind::ArenaCage | WorldKind::ArenaLarge) {
            return Err(FieldError::new("world", "must be an arena family"));
        }
        if self.train_frames < 4 {
            return Err(FieldError::new("train_frames", "must be at least 4"));
        }
        if self.eval_frames == 0 {
            return Err(FieldError::new("eval_frames", "must be at least 1"));
        }
        if self.crops_per_object < 2 {
            return Err(FieldError::new("crops_per_object", "must be at least 2"));
        }
        self.segmenter
            .model
            .validate()
            .map_err(|e| FieldError::new(format!("segmenter.{}", e.field), e.problem))?;
        if self.segmenter.model.input_channels != 3 {
            return Err(FieldError::new(
                "segmenter.model.input_channels",
                "must be 3: the objectness segmenter reads RGB frames",
            ));
        }
        if self.segmenter.batch == 0 {
            return Err(FieldError::new("segmenter.batch", "must be at least 1"));
        }
        for (name, lr) in [
            ("segmenter.learning_rate", self.segmenter.learning_rate),
            ("crop_learning_rate", self.crop_learning_rate),
            ("phrase_learning_rate", self.phrase_learning_rate),
        ] {
            if !(lr.is_finite() && lr > 0.0) {
                return Err(FieldError::new(name, "must be positive"));
            }
        }
        Ok(())
    }

    /// The AR settings of frames with objects of `set` at the segmenter's size.
    pub fn ar(&self, set: LandmarkSet) -> ArConfig {
        let mut c = ArConfig {
            world: self.world,
            landmark_set: set,
            ..ArConfig::default()
        };
        c.intrinsics.width = self.segmenter.model.width as u32;
        c.intrinsics.height = self.segmenter.model.height as u32;
        c
    }

    /// The networks' frame size (the segmenter's input).
    pub fn size(&self) -> ImageSize {
        ImageSize {
            width: self.segmenter.model.width,
            height: self.segmenter.model.height,
        }
    }
}

/// Grounding metrics of one evaluation split.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct GroundingMetrics {
    /// Frames evaluated.
    pub frames: usize,
    /// Objects asked about (at least [`MIN_VISIBLE_PIXELS`] visible, and in the database).
    pub objects: usize,
    /// Visible objects not asked about because the database does not hold them.
    #[serde(default)]
    pub not_in_database: usize,
    /// Fraction of those objects with a proposal of box IoU >= [`HIT_IOU`].
    pub proposal_recall: f64,
    /// Pixel IoU of the objectness mask against every landmark's exact mask, pooled.
    pub mask_iou: f64,
    /// Fraction of references (an object's database phrase) whose best-aligned proposal
    /// is that object's (box IoU >= [`HIT_IOU`]).
    pub alignment_accuracy: f64,
    /// Among the objects found by a proposal, the fraction whose proposal's most likely
    /// database object is the object itself.
    pub box_identity_accuracy: f64,
}

/// What [`train_grounding`] measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroundingReport {
    /// The settings.
    pub config: GroundingTrainConfig,
    /// Segmenter loss at the last logged step.
    pub segmenter_loss: f32,
    /// Crop embedding triplet loss, mean of the first and of the last 20 steps.
    pub crop_loss: [f32; 2],
    /// Phrase embedding triplet loss, mean of the first and of the last 20 steps.
    pub phrase_loss: [f32; 2],
    /// Crop exemplars trained on.
    pub crops: usize,
    /// On frames of the training objects (not trained on).
    pub seen: GroundingMetrics,
    /// On frames of the held-out objects, added to the database without retraining.
    pub unseen: GroundingMetrics,
    /// Snapshot id of the database of the `unseen` evaluation.
    pub unseen_database: String,
    /// Wall time of the whole run, seconds.
    pub seconds: f64,
}

impl GroundingReport {
    /// The evaluation as a Markdown table.
    pub fn markdown(&self) -> String {
        let mut s = String::from(
            "| objects | frames | asked | proposal recall | mask IoU | alignment accuracy | box identity |\n|---|---|---|---|---|---|---|\n",
        );
        for (name, m) in [
            ("seen", &self.seen),
            ("unseen (added, no retraining)", &self.unseen),
        ] {
            s.push_str(&format!(
                "| {name} | {} | {} | {:.3} | {:.3} | {:.3} | {:.3} |\n",
                m.frames,
                m.objects,
                m.proposal_recall,
                m.mask_iou,
                m.alignment_accuracy,
                m.box_identity_accuracy
            ));
        }
        s.push_str(&format!(
            "\ncrop triplet loss {:.3} -> {:.3} ({} crops); phrase triplet loss {:.3} -> {:.3}; segmenter loss {:.3}; {:.0} s\n",
            self.crop_loss[0],
            self.crop_loss[1],
            self.crops,
            self.phrase_loss[0],
            self.phrase_loss[1],
            self.segmenter_loss,
            self.seconds
        ));
        s
    }
}

fn sim_err(e: impl std::fmt::Display) -> LearnError {
    LearnError::Sim(e.to_string())
}

/// `n` AR frames of `cfg` from seed `first_seed` on.
pub fn ar_frames(
    renderer: &mut Renderer,
    cfg: &ArConfig,
    first_seed: u64,
    n: usize,
    progress: &mut dyn Progress,
) -> Result<Vec<ArSample>, LearnError> {
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        if i % 50 == 0 {
            check_cancelled(progress)?;
            progress.update(i as u64, "rendering AR frames");
        }
        out.push(ar::generate(renderer, cfg, first_seed + i as u64).map_err(sim_err)?);
    }
    Ok(out)
}

fn mean(v: &[f32]) -> f32 {
    v.iter().sum::<f32>() / v.len().max(1) as f32
}

fn ends(losses: &[f32]) -> [f32; 2] {
    let n = losses.len().min(20);
    [mean(&losses[..n]), mean(&losses[losses.len() - n..])]
}

/// The objectness target of an AR mask (object index per pixel): 1 on objects; with
/// `separate`, 0 on every object pixel with a 4-neighbour of another object, a 2-pixel gap
/// between touching objects.
pub fn objectness_target(mask: &image::GrayImage, separate: bool) -> Vec<u8> {
    let (w, h) = (mask.width() as usize, mask.height() as usize);
    let m = mask.as_raw();
    (0..w * h)
        .map(|i| {
            let v = m[i];
            if v == 0 {
                return 0;
            }
            if !separate {
                return 1;
            }
            let (x, y) = (i % w, i / w);
            let other = |j: usize| m[j] != 0 && m[j] != v;
            let touching = (x > 0 && other(i - 1))
                || (x + 1 < w && other(i + 1))
                || (y > 0 && other(i - w))
                || (y + 1 < h && other(i + w));
            u8::from(!touching)
        })
        .collect()
}

/// Seeds of the evaluation frames, far from the training ones.
const EVAL_SEED_OFFSET: u64 = 1 << 32;

/// Trains the grounding networks into run directory `out` (`objectness/`,
/// `crop_embedding/`, `phrase_embedding/`, then `report.json`) and evaluates them, on the
/// CPU backend, from the saved files. Resumable: a rerun on the same directory (with the same
/// config) keeps every network already trained, trains the rest and evaluates again; the AR
/// frames are rendered again when a stage that needs them has not finished (the same frames,
/// by seed). `device` trains (autodiff is added here).
pub fn train_grounding(
    cfg: &GroundingTrainConfig,
    out: &Path,
    renderer: &mut Renderer,
    device: &Device,
    progress: &mut dyn Progress,
) -> Result<GroundingReport, LearnError> {
    cfg.validate()?;
    let started = std::time::Instant::now();
    let run = RunDir::open(out, cfg)?;
    let base = cfg.seed.wrapping_mul(1_000_003);
    let train = if run.finished(OBJECTNESS_DIR) && run.finished(CROP_DIR) {
        Vec::new()
    } else {
        progress.stage("frames", cfg.train_frames as u64);
        ar_frames(
            renderer,
            &cfg.ar(LandmarkSet::Seen),
            base,
            cfg.train_frames,
            progress,
        )?
    };
    let segmenter_loss = run.stage(
        OBJECTNESS_DIR,
        cfg.segmenter.steps as u64,
        progress,
        |dir| stage_result(dir, "final_loss"),
        |dir, progress| train_objectness(cfg, &train, dir, device, progress),
    )?;
    let (crops, crop_loss) = run.stage(
        CROP_DIR,
        cfg.crop_steps as u64,
        progress,
        |dir| Ok((stage_result(dir, "crops")?, stage_result(dir, "loss")?)),
        |dir, progress| train_crop_embedding(cfg, renderer, &train, base, dir, device, progress),
    )?;
    let phrase_loss = run.stage(
        PHRASE_DIR,
        cfg.phrase_steps as u64,
        progress,
        |dir| stage_result(dir, "loss"),
        |dir, progress| train_phrase_embedding(cfg, dir, device, progress),
    )?;
    check_cancelled(progress)?;

    let cpu = Device::flex();
    let models = GroundingModels::load(out, &cpu)?;
    let (seen, unseen, unseen_database) = evaluate_splits(cfg, &models, renderer, base, progress)?;
    let report = GroundingReport {
        config: cfg.clone(),
        segmenter_loss,
        crop_loss,
        phrase_loss,
        crops,
        seen,
        unseen,
        unseen_database,
        seconds: started.elapsed().as_secs_f64(),
    };
    run.write_report(&report, &report.markdown())?;
    Ok(report)
}

/// A value a finished training stage recorded in its checkpoint (`metadata.results.<key>`).
fn stage_result<T: serde::de::DeserializeOwned>(dir: &Path, key: &str) -> Result<T, LearnError> {
    let ck = checkpoint::load_config(dir)?;
    serde_json::from_value(ck.metadata["results"][key].clone()).map_err(|e| {
        LearnError::Checkpoint {
            path: dir.display().to_string(),
            problem: format!("metadata.results.{key}: {e}"),
        }
    })
}

/// Saves a stage's network as checkpoint `dir`, with the run's settings and the stage's
/// `results` (what a resumed run reports) in its metadata.
fn save_stage<M: burn::module::Module + burn::store::ModuleSnapshot>(
    dir: &Path,
    architecture: Architecture,
    model: &M,
    cfg: &GroundingTrainConfig,
    results: serde_json::Value,
) -> Result<(), LearnError> {
    let mut ck = CheckpointConfig::new(architecture, 0);
    ck.metadata = serde_json::json!({"config": cfg, "results": results});
    checkpoint::save(dir, &ck, model, None)
}

/// Stage `objectness`: the objectness U-Net trained on the AR frames `train`, saved in
/// `dir`. Returns its last logged loss.
fn train_objectness(
    cfg: &GroundingTrainConfig,
    train: &[ArSample],
    dir: &Path,
    device: &Device,
    progress: &mut dyn Progress,
) -> Result<f32, LearnError> {
    let samples: Vec<MaskedFrame> = train
        .iter()
        .map(|s| MaskedFrame {
            rgb: s.image.as_raw().clone(),
            mask: objectness_target(&s.mask, cfg.separate_touching),
        })
        .collect();
    let (objectness, loss) = train_segmenter(
        &cfg.segmenter,
        &samples,
        cfg.size(),
        cfg.seed,
        device,
        &mut |step, loss| {
            progress.update(step as u64, &format!("loss {loss:.4}"));
            progress.metric("objectness/loss", step as u64, f64::from(loss));
        },
    )?;
    let architecture = Architecture::of(&cfg.segmenter.model)?;
    save_stage(
        dir,
        architecture,
        &objectness,
        cfg,
        serde_json::json!({"final_loss": loss}),
    )?;
    Ok(loss)
}

/// Stage `crop_embedding`: the built-in objects' crops rendered and cut from the AR frames
/// `train`, and the crop embedding trained on them, saved in `dir`. Returns the crops
/// trained on and the loss at both ends of training.
fn train_crop_embedding(
    cfg: &GroundingTrainConfig,
    renderer: &mut Renderer,
    train: &[ArSample],
    base: u64,
    dir: &Path,
    device: &Device,
    progress: &mut dyn Progress,
) -> Result<(usize, [f32; 2]), LearnError> {
    progress.stage("crops", builtin_landmarks().len() as u64);
    let defs = builtin_landmarks();
    let crops = training_crops(renderer, &defs, train, cfg.crops_per_object, base, progress)?;
    let n_crops = crops.iter().map(Vec::len).sum();
    progress.stage(CROP_DIR, cfg.crop_steps as u64);
    let crop_cfg = CropTraining {
        steps: cfg.crop_steps,
        learning_rate: cfg.crop_learning_rate,
        seed: cfg.seed,
        ..CropTraining::default()
    };
    let (crop_net, losses) = crop_embedding::train(&crops, &crop_cfg, &device.clone().autodiff())?;
    for (k, l) in losses.iter().enumerate().step_by(50) {
        progress.metric("crop_embedding/loss", k as u64, f64::from(*l));
    }
    let loss = ends(&losses);
    let architecture = Architecture::fixed(CropEmbedding::ARCHITECTURE);
    let results = serde_json::json!({"crops": n_crops, "loss": loss});
    save_stage(dir, architecture, &crop_net, cfg, results)?;
    Ok((n_crops, loss))
}

/// Stage `phrase_embedding`: the phrase embedding trained on the built-in objects' phrases,
/// saved in `dir`. Returns the loss at both ends of training.
fn train_phrase_embedding(
    cfg: &GroundingTrainConfig,
    dir: &Path,
    device: &Device,
    progress: &mut dyn Progress,
) -> Result<[f32; 2], LearnError> {
    let defs = builtin_landmarks();
    let phrase_objects: Vec<Vec<String>> = defs.iter().map(|d| database_phrases(d)).collect();
    let phrase_cfg = PhraseTraining {
        steps: cfg.phrase_steps,
        learning_rate: cfg.phrase_learning_rate,
        seed: cfg.seed,
        ..PhraseTraining::default()
    };
    let (phrase_net, losses) =
        phrase_embedding::train(&phrase_objects, &phrase_cfg, &device.clone().autodiff())?;
    for (k, l) in losses.iter().enumerate().step_by(50) {
        progress.metric("phrase_embedding/loss", k as u64, f64::from(*l));
    }
    let loss = ends(&losses);
    let architecture = Architecture::fixed(PhraseEmbedding::ARCHITECTURE);
    save_stage(
        dir,
        architecture,
        &phrase_net,
        cfg,
        serde_json::json!({"loss": loss}),
    )?;
    Ok(loss)
}

/// The evaluation: `models` on fresh AR frames of the training objects with the built-in
/// database, then on frames of the held-out objects once they are added to it (no network
/// retrained). Returns both metrics and the second database's snapshot id.
fn evaluate_splits(
    cfg: &GroundingTrainConfig,
    models: &GroundingModels,
    renderer: &mut Renderer,
    base: u64,
    progress: &mut dyn Progress,
) -> Result<(GroundingMetrics, GroundingMetrics, String), LearnError> {
    let cpu = Device::flex();
    progress.stage("evaluation", 2 * cfg.eval_frames as u64);
    let mut db = built_in_database(renderer)?;
    let seen_frames = ar_frames(
        renderer,
        &cfg.ar(LandmarkSet::Seen),
        base + EVAL_SEED_OFFSET,
        cfg.eval_frames,
        progress,
    )?;
    let seen = evaluate(
        models,
        &EmbeddedDatabase::new(models, &db, &cpu)?,
        &seen_frames,
        &cpu,
    )?;
    for def in novel_objects().iter().filter(|d| is_held_out(d.name)) {
        db.insert(landmark_entry(renderer, def, false).map_err(sim_err)?)?;
    }
    let unseen_frames = ar_frames(
        renderer,
        &cfg.ar(LandmarkSet::Unseen),
        base + 2 * EVAL_SEED_OFFSET,
        cfg.eval_frames,
        progress,
    )?;
    let embedded = EmbeddedDatabase::new(models, &db, &cpu)?;
    let unseen = evaluate(models, &embedded, &unseen_frames, &cpu)?;
    for (split, m) in [("seen", &seen), ("unseen", &unseen)] {
        for (name, v) in [
            ("proposal_recall", m.proposal_recall),
            ("mask_iou", m.mask_iou),
            ("alignment_accuracy", m.alignment_accuracy),
            ("box_identity_accuracy", m.box_identity_accuracy),
        ] {
            progress.metric(&format!("eval/{split}/{name}"), 0, v);
        }
    }
    Ok((seen, unseen, embedded.snapshot))
}

/// The crop embedding's training data, per object of `defs`: `per_object` rendered views
/// (seeded from `base` and the object's index) and the object cut out of every AR frame of
/// `train` that shows at least [`MIN_VISIBLE_PIXELS`] of it.
fn training_crops(
    renderer: &mut Renderer,
    defs: &[&'static aviary_sim::world::landmarks::LandmarkDef],
    train: &[ArSample],
    per_object: usize,
    base: u64,
    progress: &mut dyn Progress,
) -> Result<Vec<Vec<image::RgbImage>>, LearnError> {
    let mut crops: Vec<Vec<image::RgbImage>> = Vec::with_capacity(defs.len());
    for (i, def) in defs.iter().enumerate() {
        let seed = base ^ (0x5eed_0000 + i as u64);
        crops.push(render_crops(renderer, def, 1.0, per_object, seed).map_err(sim_err)?);
        progress.update(i as u64 + 1, def.name);
    }
    for s in train {
        for o in &s.record.objects {
            if o.pixels < MIN_VISIBLE_PIXELS {
                continue;
            }
            let Some(i) = defs.iter().position(|d| d.name == o.name) else {
                continue;
            };
            if let Some(c) = crop_box(&s.image, o.bbox, 0.1) {
                crops[i].push(c);
            }
        }
    }
    Ok(crops)
}

/// The built-in database, rendered.
pub fn built_in_database(renderer: &mut Renderer) -> Result<ObjectDatabase, LearnError> {
    aviary_sim::object_database::builtin::builtin_database(renderer).map_err(sim_err)
}

/// Grounding metrics of `models` with database `db` on AR `frames`: every object with
/// [`MIN_VISIBLE_PIXELS`] that the database holds is referred to by its first database
/// phrase.
pub fn evaluate(
    models: &GroundingModels,
    db: &EmbeddedDatabase,
    frames: &[ArSample],
    device: &Device,
) -> Result<GroundingMetrics, LearnError> {
    let mut m = GroundingMetrics {
        frames: frames.len(),
        ..GroundingMetrics::default()
    };
    let (mut inter, mut union) = (0u64, 0u64);
    let (mut found, mut aligned, mut identified) = (0usize, 0usize, 0usize);
    for s in frames {
        let visible = s
            .record
            .objects
            .iter()
            .filter(|o| o.pixels >= MIN_VISIBLE_PIXELS);
        let (asked, absent): (Vec<_>, Vec<_>) = visible.partition(|o| db.names.contains(&o.name));
        m.not_in_database += absent.len();
        let texts: Vec<String> = asked
            .iter()
            .map(|o| {
                landmarks::find(&o.name)
                    .and_then(|d| database_phrases(d).into_iter().next())
                    .unwrap_or_else(|| o.name.clone())
            })
            .collect();
        let refs: Vec<&str> = texts.iter().map(String::as_str).collect();
        let posteriors = db.reference_posteriors(models, &refs, device)?;
        let references: Vec<(String, Vec<f32>)> = texts.into_iter().zip(posteriors).collect();
        let g = ground_frames(models, db, &[s.image.as_raw()], &references, device)?;
        let Some(g) = g.into_iter().next() else {
            continue;
        };
        let mut predicted = vec![false; g.width * g.height];
        for p in &g.proposals {
            for &i in &p.pixels {
                predicted[i as usize] = true;
            }
        }
        for (t, p) in s.mask.as_raw().iter().zip(&predicted) {
            inter += u64::from(*t > 0 && *p);
            union += u64::from(*t > 0 || *p);
        }
        for (o, r) in asked.iter().zip(&g.references) {
            m.objects += 1;
            let hit = g
                .proposals
                .iter()
                .enumerate()
                .filter(|(_, p)| box_iou(p.bbox, o.bbox) >= HIT_IOU)
                .max_by(|a, b| box_iou(a.1.bbox, o.bbox).total_cmp(&box_iou(b.1.bbox, o.bbox)));
            if let Some((k, _)) = hit {
                found += 1;
                identified += usize::from(g.box_objects[k].0 == o.name);
            }
            if let Some(b) = r.best {
                aligned += usize::from(box_iou(g.proposals[b].bbox, o.bbox) >= HIT_IOU);
            }
        }
    }
    let frac = |a: usize, b: usize| if b > 0 { a as f64 / b as f64 } else { 0.0 };
    m.proposal_recall = frac(found, m.objects);
    m.alignment_accuracy = frac(aligned, m.objects);
    m.box_identity_accuracy = frac(identified, found);
    m.mask_iou = if union > 0 {
        inter as f64 / union as f64
    } else {
        0.0
    };
    Ok(m)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn touching_objects_get_a_gap_in_the_objectness_target() {
        // A 6 x 1 strip: object 1 on x = 0..3, object 2 on x = 3..5, background at x = 5.
        let mask = image::GrayImage::from_raw(6, 1, vec![1, 1, 1, 2, 2, 0]).expect("size");
        assert_eq!(objectness_target(&mask, false), vec![1, 1, 1, 1, 1, 0]);
        // The two pixels where 1 meets 2 drop out; an object's edge against the background
        // stays.
        assert_eq!(objectness_target(&mask, true), vec![1, 1, 0, 0, 1, 0]);
    }

    #[test]
    fn bad_settings_name_their_field() {
        let mut c = GroundingTrainConfig {
            world: WorldKind::Orchard,
            ..GroundingTrainConfig::default()
        };
        assert_eq!(c.validate().map_err(|e| e.field), Err("world".into()));
        c.world = WorldKind::ArenaCage;
        c.segmenter.model.width = 130;
        assert_eq!(
            c.validate().map_err(|e| e.field),
            Err("segmenter.model.width".into())
        );
        c.segmenter.model.width = 128;
        c.segmenter.model.input_channels = 4;
        assert_eq!(
            c.validate().map_err(|e| e.field),
            Err("segmenter.model.input_channels".into())
        );
    }
}
