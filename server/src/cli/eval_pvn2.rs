//! `aviary eval pvn2 --checkpoint DIR [--instructions FILE.json] [--episodes N]
//! [--policy student|oracle|baseline] [--stop-threshold P] [--json]`: flies a trained PVN2 (or the carrot oracle,
//! or the instruction-blind average baseline of the run) in rendered episodes and scores them
//! with drif's metrics. Without `--instructions` it flies the run's held-out generated
//! evaluation episodes; with it, exactly the instructions of that file (layouts, texts and
//! ground-truth paths as `aviary instructions` writes them).

use std::path::PathBuf;

use anyhow::Context;
use aviary_learners::pvn::eval::EvalSet;
use aviary_learners::pvn::pipeline::{
    Pvn2EvalPolicy, eval_set, evaluate_policy, load_baseline, load_networks, read_config,
};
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
    /// Print one JSON object instead of Markdown.
    #[arg(long)]
    json: bool,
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
            Some(load_networks(&a.checkpoint, &device).map_err(checkpoint)?.1)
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
        println!(
            "{}",
            serde_json::to_string_pretty(&report).context("report")?
        );
    } else {
        println!("{}", report.markdown());
    }
    Ok(())
}
