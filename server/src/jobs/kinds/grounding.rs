//! `grounding` jobs: the few-shot grounding networks trained in the job's directory
//! (`aviary train grounding`), or taken unchanged from the `start_from` grounding job, then
//! evaluated with the server's object database as it is when the job runs. The database is
//! saved into the job's directory and named in the result by its snapshot id, with the
//! networks' file checksums (equal before and after: the evaluation reads the networks, an
//! object added to the database never changes them).
//!
//! The evaluation grounds AR frames of `landmarks` objects (metrics `eval/...`) and flies
//! instruction episodes in arenas of those objects with the carrot oracle, grounding every
//! frame (metrics `flights/...`); the flights are logged with `/grounding/masks`,
//! `/grounding/map` and `/grounding/references`.

use std::path::PathBuf;
use std::sync::atomic::Ordering;

use serde::Serialize;

use aviary_learners::grounding::flights::{FlightGroundingMetrics, GroundedFlight, MAP_CELLS};
use aviary_learners::grounding::job_config::GroundingJobConfig;
use aviary_learners::grounding::training::{GroundingMetrics, GroundingReport, train_grounding};
use aviary_learners::grounding::{GroundingEvalConfig, GroundingEvaluation, evaluate_grounding};
use aviary_learners::pipeline::Progress;
use aviary_sim::render::Renderer;

use aviary_proto::FieldError;
use aviary_proto::jobs::{Job, JobSpec, KindRules, StartFrom};

use crate::episode_log::{ImageSeries, JsonSeries, LogExtras, MapLayer};
use crate::jobs::episode_logging::finish_training_job;
use crate::jobs::hub::JobContext;
use crate::jobs::job_error::JobError;
use crate::jobs::job_kind::{ConfigDoc, JobKindDef, config_field, decode_config, require_finished};
use crate::jobs::progress::JobProgress;

/// The `grounding` kind.
pub struct Grounding;

/// The grounding configuration of a spec (the job's seed replaces the training's).
fn config(spec: &JobSpec) -> Result<GroundingJobConfig, FieldError> {
    let mut cfg: GroundingJobConfig = decode_config(spec)?;
    cfg.train.seed = spec.seed;
    cfg.validate().map_err(config_field)?;
    Ok(cfg)
}

impl JobKindDef for Grounding {
    fn name(&self) -> &'static str {
        "grounding"
    }

    fn summary(&self) -> &'static str {
        "few-shot object grounding: the objectness segmenter and the crop and phrase embeddings trained on AR frames of the training objects (or taken unchanged from the `start_from` grounding job), then evaluated with the server's object database on AR frames (`eval/proposal_recall`, `eval/mask_iou`, `eval/alignment_accuracy`) and along rendered instruction flights (`flights/reference_accuracy`, `flights/in_view_accuracy`), which are logged with `/grounding/masks`, `/grounding/map` and `/grounding/references`. The result names the database snapshot it used and the networks' file checksums."
    }

    fn rules(&self) -> KindRules {
        KindRules {
            start_from: StartFrom::Optional,
            ..KindRules::default()
        }
    }

    fn config_doc(&self) -> ConfigDoc {
        ConfigDoc::of::<GroundingJobConfig>(
            "A grounding job's config (examples/jobs/grounding.json); every field is optional and defaults as shown. The job's `seed` replaces `train.seed`. With `start_from` (a succeeded grounding job) `train` is not used: that job's networks are evaluated unchanged. The evaluation uses the server's object database as it is when the job runs (`GET /v1/objects`); objects of `landmarks` it does not hold are not asked about.",
        )
    }

    fn check_config(&self, spec: &JobSpec) -> Result<(), FieldError> {
        config(spec).map(|_| ())
    }

    /// A grounding job evaluates the networks of a succeeded grounding job.
    fn check_start(&self, _spec: &JobSpec, start: &Job) -> Result<(), FieldError> {
        require_finished(start, &["grounding"], "grounding", "evaluates the networks of")
    }

    fn run(&self, ctx: &JobContext) -> Result<(), JobError> {
        run(ctx)
    }
}

/// Subdirectory of a grounding job with its networks.
pub const MODELS_DIR: &str = "models";

/// Subdirectory with the object database the job evaluated with.
pub const DATABASE_DIR: &str = "database";

/// Colours of the references' masks in `/grounding/masks` (cycled).
const COLOURS: [[u8; 3]; 4] = [[255, 60, 0], [0, 200, 255], [255, 220, 0], [200, 0, 255]];

/// A grounding job's result.
#[derive(Debug, Clone, Serialize)]
pub struct GroundingJobReport {
    /// Snapshot id of the object database the evaluation used.
    pub database_snapshot: String,
    /// Objects in it.
    pub database_objects: usize,
    /// The objects added by users (not built in).
    pub added_objects: Vec<String>,
    /// The job whose networks were evaluated (this one when it trained them).
    pub models_job: String,
    /// `(file, SHA-256)` of every network file, read after the evaluation.
    pub model_checksums: Vec<(String, String)>,
    /// On AR frames of the config's `landmarks` objects.
    pub frames: GroundingMetrics,
    /// Along the instruction flights.
    pub flights: FlightGroundingMetrics,
    /// The flights: instruction, spotted references and what each was read as.
    pub flown: Vec<FlownSummary>,
    /// The training's report, when this job trained.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub training: Option<GroundingReport>,
}

/// One flight in the result.
#[derive(Debug, Clone, Serialize)]
pub struct FlownSummary {
    /// The instruction.
    pub instruction: String,
    /// With each reference replaced by the placeholder.
    pub placeholder_text: String,
    /// The spotted references.
    pub references: Vec<String>,
    /// The landmarks the instruction is about.
    pub landmarks: Vec<String>,
}

fn failed(e: impl std::fmt::Display) -> JobError {
    JobError::Failed(e.to_string())
}

/// The camera image dimmed, each reference's mask laid over it in its colour.
fn mask_overlay(rgb: &[u8], masks: &[&[f32]]) -> Vec<u8> {
    let mut out: Vec<u8> = rgb.iter().map(|&v| (f32::from(v) * 0.45) as u8).collect();
    for (k, m) in masks.iter().enumerate() {
        let c = COLOURS[k % COLOURS.len()];
        for (i, &a) in m.iter().enumerate() {
            let a = a.clamp(0.0, 1.0);
            if a <= 0.0 {
                continue;
            }
            for ch in 0..3 {
                let v = &mut out[3 * i + ch];
                *v = (f32::from(*v) * (1.0 - a) + f32::from(c[ch]) * a) as u8;
            }
        }
    }
    out
}

/// The extra channels of one grounded flight.
fn extras(f: &GroundedFlight, width: u32, height: u32) -> LogExtras {
    let masks = ImageSeries {
        topic: "/grounding/masks",
        width,
        height,
        frames: f
            .steps
            .iter()
            .map(|s| {
                let m: Vec<&[f32]> = s
                    .grounding
                    .references
                    .iter()
                    .map(|r| r.mask.as_slice())
                    .collect();
                (s.t, mask_overlay(&s.rgb, &m))
            })
            .collect(),
    };
    let map = MapLayer {
        topic: "/grounding/map",
        cells: MAP_CELLS,
        origin: f.map_origin,
        cell_m: f.map_side_m / MAP_CELLS as f64,
        colour: [255, 60, 0],
        frames: f
            .steps
            .iter()
            .map(|s| {
                let mut v = vec![0f32; MAP_CELLS * MAP_CELLS];
                for m in &s.maps {
                    for (a, b) in v.iter_mut().zip(m) {
                        *a = a.max(*b);
                    }
                }
                (s.t, v)
            })
            .collect(),
    };
    let references = JsonSeries {
        topic: "/grounding/references",
        frames: f
            .steps
            .iter()
            .map(|s| {
                let g = &s.grounding;
                let proposals: Vec<_> = g
                    .proposals
                    .iter()
                    .zip(&g.box_objects)
                    .map(|(p, (name, prob))| {
                        serde_json::json!({"bbox": p.bbox, "objectness": p.objectness, "pixels": p.pixels.len(), "object": name, "p_object": prob})
                    })
                    .collect();
                let refs: Vec<_> = g
                    .references
                    .iter()
                    .map(|r| {
                        serde_json::json!({"text": r.text, "object": r.object.0, "p_object": r.object.1, "best": r.best, "alignment": r.alignment})
                    })
                    .collect();
                (s.t, serde_json::json!({"proposals": proposals, "references": refs}))
            })
            .collect(),
    };
    LogExtras {
        layers: vec![map],
        series: vec![references],
        images: vec![masks],
    }
}

/// Runs the grounding job of `ctx`.
fn run(ctx: &JobContext) -> Result<(), JobError> {
    let cfg = config(&ctx.job.spec)?;
    let mut progress = JobProgress::new(ctx, 0);
    let mut renderer = Renderer::new().map_err(failed)?;
    let (models_dir, models_job): (PathBuf, String) = match &ctx.job.spec.start_from {
        Some(id) => (ctx.hub.job_dir(id).join(MODELS_DIR), id.clone()),
        None => (ctx.dir.join(MODELS_DIR), ctx.job.id.clone()),
    };
    let training = if ctx.job.spec.start_from.is_none() {
        let (device, label) = aviary_learners::device::select(None)?;
        ctx.log(format!("learner device {label}"));
        let report = train_grounding(
            &cfg.train,
            &models_dir,
            &mut renderer,
            &device,
            &mut progress,
        )?;
        ctx.log(report.markdown());
        Some(report)
    } else {
        ctx.log(format!("evaluating the networks of job {models_job}"));
        None
    };
    let db = ctx.hub.objects.snapshot(&ctx.hub.store).map_err(failed)?;
    db.save(&ctx.dir.join(DATABASE_DIR)).map_err(failed)?;
    let added: Vec<String> = db
        .entries()
        .iter()
        .filter(|e| !e.builtin())
        .map(|e| e.name().to_string())
        .collect();
    ctx.log(format!("objects added by users: {}", added.join(", ")));
    let eval = GroundingEvalConfig {
        world: cfg.train.world,
        landmarks: cfg.landmarks,
        frames: cfg.eval_frames,
        flights: cfg.flights,
        seed: cfg.train.seed.wrapping_mul(1_000_003) ^ 0x9e01,
    };
    let cpu = aviary_learners::device::Device::flex();
    let GroundingEvaluation {
        snapshot,
        frames: frame_metrics,
        flown,
        flights: flight_metrics,
        model_checksums,
        vision,
    } = evaluate_grounding(&models_dir, &db, &eval, &mut renderer, &cpu, &mut progress)?;
    ctx.hub
        .episodes
        .fetch_add(flown.len() as u64, Ordering::Relaxed);
    for (name, v) in [
        ("eval/proposal_recall", frame_metrics.proposal_recall),
        ("eval/mask_iou", frame_metrics.mask_iou),
        ("eval/alignment_accuracy", frame_metrics.alignment_accuracy),
        (
            "eval/box_identity_accuracy",
            frame_metrics.box_identity_accuracy,
        ),
        (
            "flights/reference_accuracy",
            flight_metrics.reference_accuracy,
        ),
        ("flights/in_view_accuracy", flight_metrics.in_view_accuracy),
    ] {
        progress.metric(name, 0, v);
    }
    let logged: Vec<_> = flown
        .iter()
        .map(|f| {
            let e = extras(f, vision.intrinsics.width, vision.intrinsics.height);
            (f.record.clone(), e)
        })
        .collect();
    let report = GroundingJobReport {
        database_snapshot: snapshot,
        database_objects: db.len(),
        added_objects: added,
        models_job,
        model_checksums,
        frames: frame_metrics,
        flights: flight_metrics,
        flown: flown
            .iter()
            .map(|f| FlownSummary {
                instruction: f.instruction.clone(),
                placeholder_text: f.placeholder_text.clone(),
                references: f.references.clone(),
                landmarks: f.landmarks.clone(),
            })
            .collect(),
        training,
    };
    finish_training_job(ctx, &logged, &vision, &report)
}
