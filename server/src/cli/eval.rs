//! `aviary eval orchard|pvn2 --checkpoint DIR [--json]` (and `aviary eval grounding`): closed-loop evaluation of a trained
//! policy (or of its task's baselines). Orchard: by scenario, start occlusion and without
//! fruit. PVN2: see `eval_pvn2.rs`; grounding: `eval_grounding.rs`.

use std::path::PathBuf;

use anyhow::Context;
use aviary_learners::orchard::pipeline::{EvalPolicy, evaluate_policy, load_networks, read_config};
use clap::{Args, Subcommand, ValueEnum};

use super::UsageError;

/// `aviary eval ...`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    #[command(subcommand)]
    task: EvalTask,
}

#[derive(Debug, Subcommand)]
enum EvalTask {
    /// Evaluate an orchard policy.
    Orchard(OrchardEvalArgs),
    /// Evaluate a PVN2 instruction-following policy (or the oracle, or the average baseline).
    Pvn2(super::eval_pvn2::Pvn2EvalArgs),
    /// Evaluate the few-shot grounding networks on AR frames with an object database.
    Grounding(super::eval_grounding::GroundingEvalArgs),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Which {
    /// The trained student (newest checkpoint in DIR).
    Student,
    /// The naive baseline (fly at the last mask centroid); DIR gives the config.
    Baseline,
    /// The privileged searching DDP teacher (the students' upper bound); DIR gives the config.
    Teacher,
}

#[derive(Debug, Args)]
struct OrchardEvalArgs {
    /// A training output directory (`aviary train orchard --out DIR`).
    #[arg(long)]
    checkpoint: PathBuf,
    /// Which policy flies.
    #[arg(long, value_enum, default_value = "student")]
    policy: Which,
    /// Head-on and hidden episodes each (default: the run's eval config).
    #[arg(long)]
    episodes: Option<usize>,
    /// Runs per occlusion bin (default: the run's eval config; 0 skips).
    #[arg(long)]
    per_bin: Option<usize>,
    /// Override the empty-mask failsafe: never, always, after-seen.
    #[arg(long)]
    empty_mask: Option<String>,
    /// Override how many frames the mask may stay empty before the empty-mask failsafe acts
    /// (the network's last waypoints fly meanwhile; 0 = at once).
    #[arg(long)]
    empty_mask_grace_frames: Option<usize>,
    /// Override the fewest mask pixels that count as a sighting (fewer: the mask is empty).
    #[arg(long)]
    min_mask_pixels: Option<usize>,
    /// Override the segmenter probability above which a pixel is fruit (0.5 by default).
    #[arg(long)]
    mask_threshold: Option<f64>,
    /// Override the waypoint decoding window (0 = argmax).
    #[arg(long)]
    decode_window: Option<usize>,
    /// Override how far (degrees) the empty-mask search yaws before the learned search
    /// takes over again (0 = never).
    #[arg(long)]
    search_give_up_deg: Option<f64>,
    /// Override how far the empty-mask search backs away per action, metres (0 = turn in
    /// place).
    #[arg(long)]
    search_backoff_m: Option<f64>,
    /// Override the large-mask failsafe: back away this far per action, metres (0 = hover).
    #[arg(long)]
    close_backoff_m: Option<f64>,
    /// Also write every episode (seed, outcome, why it failed, closest approach, where the
    /// fruit was lost) to this file, one JSON object per line.
    #[arg(long)]
    episodes_out: Option<PathBuf>,
    /// Print JSON instead of Markdown.
    #[arg(long)]
    json: bool,
}

/// Runs `aviary eval`.
pub fn run(args: EvalArgs) -> anyhow::Result<()> {
    let a = match args.task {
        EvalTask::Orchard(a) => a,
        EvalTask::Pvn2(a) => return super::eval_pvn2::run(a),
        EvalTask::Grounding(a) => return super::eval_grounding::run(a),
    };
    // Inference runs on the CPU backend: batches are small and frames come from the CPU.
    let (device, _) = aviary_learners::device::select(Some("flex")).map_err(super::learn_error)?;
    let mut renderer = aviary_sim::render::Renderer::new().context("renderer")?;
    let (mut cfg, nets) = match a.policy {
        Which::Student => {
            let (cfg, nets, step) = load_networks(&a.checkpoint, &device)
                .map_err(|e| UsageError(format!("--checkpoint: {e}")))?;
            tracing::info!(step, "evaluating the student");
            (cfg, Some(nets))
        }
        Which::Baseline | Which::Teacher => (
            read_config(&a.checkpoint).map_err(|e| UsageError(format!("--checkpoint: {e}")))?,
            None,
        ),
    };
    if let Some(n) = a.episodes {
        cfg.eval.head_on = n;
        cfg.eval.hidden = n;
    }
    if let Some(m) = &a.empty_mask {
        cfg.policy.empty_mask = serde_json::from_value(serde_json::Value::String(m.clone()))
            .map_err(|_| {
                UsageError(format!(
                    "--empty-mask: {m:?} is not never, always or after-seen"
                ))
            })?;
    }
    if let Some(g) = a.empty_mask_grace_frames {
        cfg.policy.empty_mask_grace_frames = g;
    }
    if let Some(n) = a.min_mask_pixels {
        cfg.policy.min_mask_pixels = n;
    }
    if let Some(t) = a.mask_threshold {
        if !(t > 0.0 && t < 1.0) {
            return Err(UsageError("--mask-threshold: must be between 0 and 1".into()).into());
        }
        cfg.policy.mask_threshold = t;
    }
    if let Some(w) = a.decode_window {
        cfg.policy.decode_window = w;
    }
    if let Some(g) = a.search_give_up_deg {
        if !(g.is_finite() && g >= 0.0) {
            return Err(UsageError("--search-give-up-deg: must be 0 or more".into()).into());
        }
        cfg.policy.search_give_up_deg = g;
    }
    if let Some(b) = a.search_backoff_m {
        if !(b.is_finite() && b >= 0.0) {
            return Err(UsageError("--search-backoff-m: must be 0 or more".into()).into());
        }
        cfg.policy.search_backoff_m = b;
    }
    if let Some(b) = a.close_backoff_m {
        if !(b.is_finite() && b >= 0.0) {
            return Err(UsageError("--close-backoff-m: must be 0 or more".into()).into());
        }
        cfg.policy.close_backoff_m = b;
    }
    if let Some(n) = a.per_bin {
        cfg.eval.per_occlusion_bin = n;
    }
    let label = match a.policy {
        Which::Student => "student",
        Which::Baseline => "naive-baseline",
        Which::Teacher => "teacher",
    };
    let policy = match (&nets, a.policy) {
        (Some(n), _) => EvalPolicy::Student(n),
        (None, Which::Teacher) => EvalPolicy::Teacher,
        (None, _) => EvalPolicy::Baseline,
    };
    let report =
        evaluate_policy(&cfg, &mut renderer, policy, label, &device).map_err(super::learn_error)?;
    if let Some(path) = &a.episodes_out {
        let mut lines = String::new();
        for e in &report.episodes {
            lines.push_str(&serde_json::to_string(e).context("episode")?);
            lines.push('\n');
        }
        std::fs::write(path, lines)
            .with_context(|| format!("--episodes-out {}", path.display()))?;
    }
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
