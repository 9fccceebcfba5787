//! `aviary eval grounding --models DIR [--objects DB] [--landmarks unseen|seen|catalogue]
//! [--frames N] [--seed S] [--flights N] [--json]`: the grounding networks of `aviary train grounding`
//! (or of a grounding job's `models/`) on fresh AR frames, with an object database: by
//! default the built-in objects plus the 12 held-out ones, rendered as a user would add
//! them; with `--objects`, a saved database (a grounding job's `database/`). The networks
//! are only read.

use std::path::PathBuf;

use anyhow::Context;
use aviary_learners::grounding::models::model_checksums;
use aviary_learners::grounding::training::{GroundingTrainConfig, built_in_database};
use aviary_learners::grounding::{GroundingEvalConfig, evaluate_grounding};
use aviary_learners::pipeline::Silent;
use aviary_proto::world::LandmarkSet;
use aviary_sim::object_database::ObjectDatabase;
use aviary_sim::object_database::builtin::landmark_entry;
use aviary_sim::world::novel_objects::{is_held_out, novel_objects};
use clap::Args;

use super::UsageError;

/// `aviary eval grounding`.
#[derive(Debug, Args)]
pub struct GroundingEvalArgs {
    /// The networks: an `aviary train grounding --out` directory or a job's `models/`.
    #[arg(long)]
    models: PathBuf,
    /// A saved object database directory (default: built-in plus the held-out objects).
    #[arg(long)]
    objects: Option<PathBuf>,
    /// Which objects the AR frames show: unseen (the held-out novel objects), seen (the
    /// catalogue and the training novel objects) or catalogue.
    #[arg(long, value_parser = super::ar_dataset::parse_landmark_set, default_value = "unseen")]
    landmarks: LandmarkSet,
    /// AR frames to evaluate on.
    #[arg(long, default_value_t = 100)]
    frames: usize,
    /// Seed of the frames (and of the flights' layouts).
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Also fly this many oracle instruction episodes in arenas of `--landmarks` objects,
    /// grounding the instruction's references at every step.
    #[arg(long, default_value_t = 0)]
    flights: usize,
    /// Print one JSON object instead of Markdown.
    #[arg(long)]
    json: bool,
}

/// The object database of an evaluation: `--objects` (a saved database directory), or the
/// built-in objects plus the held-out ones, rendered as a user would add them.
pub(super) fn database(
    objects: Option<&std::path::Path>,
    renderer: &mut aviary_sim::render::Renderer,
) -> anyhow::Result<ObjectDatabase> {
    let db = match objects {
        Some(dir) => ObjectDatabase::load(dir)
            .map_err(|e| UsageError(format!("--objects {}: {e}", dir.display())))?,
        None => {
            let mut db = built_in_database(renderer).map_err(super::learn_error)?;
            for def in novel_objects().iter().filter(|d| is_held_out(d.name)) {
                db.insert(landmark_entry(renderer, def, false).context("rendering crops")?)
                    .map_err(UsageError::from)?;
            }
            db
        }
    };
    if db.is_empty() {
        return Err(UsageError("--objects: the database holds no object".into()).into());
    }
    Ok(db)
}

/// Runs `aviary eval grounding`.
pub fn run(a: GroundingEvalArgs) -> anyhow::Result<()> {
    if a.frames == 0 {
        return Err(UsageError("--frames: must be at least 1".into()).into());
    }
    let models_err = |e: aviary_learners::LearnError| UsageError(format!("--models: {e}"));
    let device = aviary_learners::device::Device::flex();
    // Checked before the renderer starts, so a wrong path fails at once.
    model_checksums(&a.models).map_err(models_err)?;
    let mut renderer = aviary_sim::render::Renderer::new().context("renderer")?;
    let db = database(a.objects.as_deref(), &mut renderer)?;
    let cfg = GroundingEvalConfig {
        world: GroundingTrainConfig::default().world,
        landmarks: a.landmarks,
        frames: a.frames,
        flights: a.flights,
        seed: a.seed,
    };
    let eval = evaluate_grounding(&a.models, &db, &cfg, &mut renderer, &device, &mut Silent)
        .map_err(super::learn_error)?;
    let m = &eval.frames;
    let flights = (a.flights > 0).then_some(&eval.flights);
    if a.json {
        let v = serde_json::json!({
            "database_snapshot": eval.snapshot,
            "database_objects": db.len(),
            "metrics": m,
            "flights": flights,
        });
        println!("{}", serde_json::to_string_pretty(&v).context("report")?);
    } else {
        println!(
            "| frames | asked | not in database | proposal recall | mask IoU | alignment accuracy | box identity |\n|---|---|---|---|---|---|---|\n| {} | {} | {} | {:.3} | {:.3} | {:.3} | {:.3} |\n\ndatabase {} ({} objects)",
            m.frames,
            m.objects,
            m.not_in_database,
            m.proposal_recall,
            m.mask_iou,
            m.alignment_accuracy,
            m.box_identity_accuracy,
            eval.snapshot,
            db.len()
        );
        if let Some(f) = flights {
            println!(
                "\n{} flights, {} frames: {} references spotted, {:.3} read as one of their instruction's landmarks; {:.3} of the {} landmarks named by a reference; {} frames with such a landmark in view, best-aligned proposal on it in {:.3}",
                f.episodes,
                f.frames,
                f.references,
                f.reference_accuracy,
                f.landmark_recall,
                f.landmarks,
                f.in_view_frames,
                f.in_view_accuracy
            );
        }
    }
    Ok(())
}
