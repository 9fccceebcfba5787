//! The few-shot parts of a PVN2 run (`"grounding": "few-shot"`): where its grounding
//! networks come from (a given model directory, or trained first into `<out>/grounding/`),
//! the grounder over an object database, and the grounding of the recorded flights.

use std::path::{Path, PathBuf};

use aviary_sim::object_database::ObjectDatabase;
use aviary_sim::render::Renderer;
use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use crate::LearnError;
use crate::grounding::{GroundingModels, built_in_database, train_grounding};
use crate::pipeline::{Progress, RunDir};

use super::config::Pvn2TrainConfig;
use super::few_shot::{FewShotGrounder, GroundedEpisode, ground_episodes};
use super::oracle_data::OracleEpisode;

/// The grounding networks' directory of the run in `out` with `cfg`.
pub fn models_dir(out: &Path, cfg: &Pvn2TrainConfig) -> PathBuf {
    cfg.few_shot
        .models
        .clone()
        .unwrap_or_else(|| out.join("grounding"))
}

/// The run's grounding networks: `few_shot.models`, or the ones this run trained (trained
/// now, into `<out>/grounding/`, when it has none yet).
pub fn grounding_models(
    run: &RunDir,
    out: &Path,
    cfg: &Pvn2TrainConfig,
    renderer: &mut Renderer,
    device: &Device,
    progress: &mut dyn Progress,
) -> Result<GroundingModels, LearnError> {
    let dir = models_dir(out, cfg);
    if cfg.few_shot.models.is_none() && !dir.join("report.json").exists() {
        let r = train_grounding(
            &cfg.few_shot.train,
            &run.path("grounding"),
            renderer,
            device,
            progress,
        )?;
        progress.log(&format!(
            "grounding networks: alignment accuracy {:.3} on unseen objects, {:.3} on seen",
            r.unseen.alignment_accuracy, r.seen.alignment_accuracy
        ));
    }
    load_models(&dir, cfg, device)
}

/// Loads the grounding networks of `dir`, checking they see the run's frames.
pub fn load_models(
    dir: &Path,
    cfg: &Pvn2TrainConfig,
    device: &Device,
) -> Result<GroundingModels, LearnError> {
    let models = GroundingModels::load(dir, device)?;
    let size = models.frame_size();
    let v = &cfg.vision.intrinsics;
    if (size.width, size.height) != (v.width as usize, v.height as usize) {
        return Err(LearnError::Invalid(aviary_proto::FieldError::new(
            "few_shot.models",
            format!(
                "the networks of {} ground {}x{} frames; the run renders {}x{}",
                dir.display(),
                size.width,
                size.height,
                v.width,
                v.height
            ),
        )));
    }
    Ok(models)
}

/// The grounder of a finished few-shot run in `out` over `database` (the built-in one,
/// rendered, when `None`).
pub fn run_grounder(
    out: &Path,
    cfg: &Pvn2TrainConfig,
    database: Option<&ObjectDatabase>,
    device: &Device,
) -> Result<FewShotGrounder, LearnError> {
    let models = load_models(&models_dir(out, cfg), cfg, device)?;
    match database {
        Some(db) => FewShotGrounder::new(models, db, device),
        None => {
            let mut renderer = Renderer::new().map_err(|e| LearnError::Sim(e.to_string()))?;
            FewShotGrounder::new(models, &built_in_database(&mut renderer)?, device)
        }
    }
}

/// What a few-shot run grounded against (in its report).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FewShotSummary {
    /// The grounding networks' directory.
    pub models: String,
    /// The database snapshot the training flights were grounded with.
    pub database_snapshot: String,
    /// Objects in it.
    pub database_objects: usize,
    /// Mean references spotted per training instruction.
    pub references_per_instruction: f64,
}

/// The recorded flights of both splits, grounded.
pub struct GroundedFlights {
    /// Per training flight.
    pub train: Vec<GroundedEpisode>,
    /// Per held-out flight.
    pub held: Vec<GroundedEpisode>,
    /// What they were grounded against.
    pub summary: FewShotSummary,
}

/// Grounds every frame of `train` and `held` through `grounder` (the built-in database).
pub fn ground_flights(
    grounder: &FewShotGrounder,
    models: &Path,
    database_objects: usize,
    train: &[OracleEpisode],
    held: &[OracleEpisode],
    device: &Device,
    progress: &mut dyn Progress,
) -> Result<GroundedFlights, LearnError> {
    progress.stage("grounding", (train.len() + held.len()) as u64);
    let mut done = 0u64;
    let mut tick = |_: usize| {
        done += 1;
        if done.is_multiple_of(20) {
            progress.update(done, "flights grounded");
        }
    };
    let train = ground_episodes(grounder, train, device, &mut tick)?;
    let held = ground_episodes(grounder, held, device, &mut tick)?;
    let refs: usize = train.iter().map(|g| g.references).sum();
    let summary = FewShotSummary {
        models: models.display().to_string(),
        database_snapshot: grounder.db.snapshot.clone(),
        database_objects,
        references_per_instruction: refs as f64 / train.len().max(1) as f64,
    };
    progress.log(&format!(
        "grounded {} flights against {} objects, {:.2} references per instruction",
        train.len() + held.len(),
        database_objects,
        summary.references_per_instruction
    ));
    Ok(GroundedFlights {
        train,
        held,
        summary,
    })
}
