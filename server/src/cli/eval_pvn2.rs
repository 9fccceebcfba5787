//! `aviary eval pvn2 --checkpoint DIR [--instructions FILE.json] [--episodes N]
//! [--policy student|oracle|baseline|ground-truth-maps] [--stop-threshold P]
//! [--landmarks SET] [--start-heading along-path|random] [--objects DB] [--json]`: flies a trained PVN2 (or the carrot oracle, or the
//! instruction-blind average baseline of the run) in rendered episodes and scores them with
//! drif's metrics. Without `--instructions` it flies the run's held-out generated
//! evaluation episodes (in arenas of `--landmarks` objects); with it, exactly the
//! instructions of that file (layouts, texts and ground-truth paths as `aviary
//! instructions` writes them). A few-shot run grounds through `--objects` (a saved object
//! database, e.g. a grounding job's `database/`); without it, through the built-in objects
//! plus the held-out ones, rendered as a user would add them (so `--landmarks unseen`
//! flies objects the networks never trained on, known only from the database).

use std::path::PathBuf;

use anyhow::Context;
use aviary_learners::pvn::eval::EvalSet;
use aviary_learners::pvn::few_shot::Pvn2Grounding;
use aviary_learners::runs::pvn2::{
    Pvn2EvalPolicy, eval_set, evaluate_policy, load_baseline, load_networks_with, read_config,
};
use aviary_proto::world::{LandmarkSet, StartHeading};
use aviary_sim::instructions::InstructionSet;
use clap::{Args, ValueEnum};

use super::UsageError;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Which {
    /// The trained PVN2 (newest Stage 1 checkpoint and the Stage 2 of DIR).
    Student,
    /// The carrot-planner oracle (the upper bound); DIR gives the config.
    Oracle,
    /// The instruction-blind average baseline (the mean action sequence of DIR's training
    /// flights).
    Baseline,
    /// Stage 2 of DIR flying on ground-truth visitation maps (Stage 2's upper bound).
    GroundTruthMaps,
}

/// `aviary eval pvn2`.
#[derive(Debug, Args)]
pub struct Pvn2EvalArgs {
    /// A training output directory (`aviary train pvn2 --out DIR`).
    #[arg(long)]
    checkpoint: PathBuf,
    /// Fly exactly these instructions (JSON, as `aviary instructions` writes).
    #[arg(long)]
    instructions: Option<PathBuf>,
    /// Episodes to fly (default: the run's eval config; with --instructions, all of them).
    #[arg(long)]
    episodes: Option<usize>,
    /// Which policy flies.
    #[arg(long, value_enum, default_value = "student")]
    policy: Which,
    /// Stop when P(stop) exceeds this (default: the run's `policy.stop_threshold`).
    #[arg(long)]
    stop_threshold: Option<f64>,
    /// Which objects the generated arenas hold: catalogue, seen (the catalogue and the
    /// training novel objects) or unseen (the held-out novel objects); default: the run's
    /// `eval.landmarks`.
    #[arg(long, value_parser = super::ar_dataset::parse_landmark_set)]
    landmarks: Option<LandmarkSet>,
    /// The object database a few-shot run grounds through (a saved database directory).
    #[arg(long)]
    objects: Option<PathBuf>,
    /// Which way the drone faces at the start of a generated episode: along-path (drif's
    /// template data) or random (the goal often starts out of view); default: the run's
    /// `eval.start_heading`.
    #[arg(long, value_parser = parse_start_heading)]
    start_heading: Option<StartHeading>,
    /// Print one JSON object instead of Markdown.
    #[arg(long)]
    json: bool,
}

/// Parses `--start-heading`.
fn parse_start_heading(s: &str) -> Result<StartHeading, String> {
    StartHeading::parse(s).ok_or_else(|| format!("{s:?}: must be along-path or random"))
}

/// Records which objects the generated arenas held.
fn note_landmarks(v: &mut serde_json::Value, set: LandmarkSet, generated: bool) {
    if let (Some(o), true) = (v.as_object_mut(), generated) {
        o.insert("landmarks".into(), set.as_str().into());
    }
}

/// Runs `aviary eval pvn2`.
pub fn run(a: Pvn2EvalArgs) -> anyhow::Result<()> {
    let checkpoint = |e: aviary_learners::LearnError| UsageError(format!("--checkpoint: {e}"));
    let mut cfg = read_config(&a.checkpoint).map_err(checkpoint)?;
    if let Some(t) = a.stop_threshold {
        if !(0.0..=1.0).contains(&t) {
            return Err(UsageError("--stop-threshold: must be between 0 and 1".into()).into());
        }
        cfg.policy.stop_threshold = t;
    }
    if let Some(set) = a.landmarks {
        if a.instructions.is_some() {
            return Err(UsageError(
                "--landmarks: the arenas of --instructions are given; use one of the two".into(),
            )
            .into());
        }
        cfg.eval.landmarks = set;
    }
    if let Some(h) = a.start_heading {
        if a.instructions.is_some() {
            return Err(UsageError(
                "--start-heading: the start poses of --instructions are given; use one of the two"
                    .into(),
            )
            .into());
        }
        cfg.eval.start_heading = h;
    }
    if a.objects.is_some() && cfg.grounding != Pvn2Grounding::FewShot {
        return Err(UsageError(
            "--objects: the run is not few-shot (its config has no \"grounding\": \"few-shot\")"
                .into(),
        )
        .into());
    }
    let set = match &a.instructions {
        Some(p) => {
            let set = InstructionSet::load(p)
                .map_err(|e| UsageError(format!("--instructions {}: {e}", p.display())))?;
            if set.instructions.is_empty() {
                return Err(UsageError(format!(
                    "--instructions {}: the file has no instructions",
                    p.display()
                ))
                .into());
            }
            EvalSet::File {
                set,
                limit: a.episodes,
            }
        }
        None => eval_set(&cfg, a.episodes.unwrap_or(cfg.eval.episodes)),
    };
    if set.is_empty() {
        return Err(UsageError("--episodes: must be at least 1".into()).into());
    }
    // Inference runs on the CPU backend: batches are small and frames come from the CPU.
    let (device, _) = aviary_learners::device::select(Some("flex")).map_err(super::learn_error)?;
    let mut renderer = aviary_sim::render::Renderer::new().context("renderer")?;
    let nets = match a.policy {
        Which::Student | Which::GroundTruthMaps => {
            let db = if cfg.grounding == Pvn2Grounding::FewShot {
                Some(super::eval_grounding::database(
                    a.objects.as_deref(),
                    &mut renderer,
                )?)
            } else {
                None
            };
            let nets = load_networks_with(&a.checkpoint, db.as_ref(), &device)
                .map_err(checkpoint)?
                .1;
            if let Some(g) = &nets.grounder {
                tracing::info!(
                    objects = g.db.names.len(),
                    snapshot = %g.db.snapshot,
                    "grounding through the object database"
                );
            }
            Some(nets)
        }
        _ => None,
    };
    let baseline = match a.policy {
        Which::Baseline => Some(load_baseline(&a.checkpoint).map_err(checkpoint)?),
        _ => None,
    };
    let policy = match (a.policy, &nets, &baseline) {
        (Which::Student, Some(n), _) => Pvn2EvalPolicy::Student(n),
        (Which::GroundTruthMaps, Some(n), _) => Pvn2EvalPolicy::GroundTruthMaps(n),
        (Which::Baseline, _, Some(b)) => Pvn2EvalPolicy::Baseline(b),
        _ => Pvn2EvalPolicy::Oracle,
    };
    tracing::info!(
        policy = policy.label(),
        episodes = set.len(),
        "evaluating pvn2"
    );
    let report = evaluate_policy(&cfg, &mut renderer, &set, policy, &device, &mut |_| {})
        .map_err(super::learn_error)?;
    if a.json {
        let mut v = serde_json::to_value(&report).context("report")?;
        if let (Some(o), Some(g)) = (
            v.as_object_mut(),
            nets.as_ref().and_then(|n| n.grounder.as_ref()),
        ) {
            o.insert("database_snapshot".into(), g.db.snapshot.clone().into());
            o.insert("database_objects".into(), g.db.names.len().into());
        }
        note_landmarks(&mut v, cfg.eval.landmarks, a.instructions.is_none());
        println!("{}", serde_json::to_string_pretty(&v).context("report")?);
    } else {
        println!("{}", report.markdown());
    }
    Ok(())
}
