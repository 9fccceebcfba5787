//! `aviary train orchard --config FILE.json --out DIR`: the orchard learner end to end
//! (teacher data, segmenter, imitation, DAgger, evaluation), resumable from DIR.

use std::path::PathBuf;

use anyhow::Context;
use aviary_learners::orchard::{OrchardTrainConfig, train_orchard};
use aviary_learners::pipeline::Progress;
use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};

use super::UsageError;

/// `aviary train ...`.
#[derive(Debug, Args)]
pub struct TrainArgs {
    #[command(subcommand)]
    task: TrainTask,
}

#[derive(Debug, Subcommand)]
enum TrainTask {
    /// Train the orchard fruit-approach policy (U-Net + ResNet8, DDP teacher, DAgger).
    Orchard(OrchardArgs),
}

#[derive(Debug, Args)]
struct OrchardArgs {
    /// Run configuration (JSON; every field optional, `{}` is the default run). Without it
    /// the defaults are used.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Output directory; rerunning on it resumes.
    #[arg(long, required_unless_present = "print_config")]
    out: Option<PathBuf>,
    /// Print the effective configuration (defaults filled in) as JSON and exit.
    #[arg(long)]
    print_config: bool,
    /// Learner device: flex (CPU), vulkan, cuda, auto (default: AVIARY_DEVICE or flex).
    #[arg(long)]
    device: Option<String>,
    /// Print the final report as JSON on stdout instead of Markdown.
    #[arg(long)]
    json: bool,
}

/// Progress bars on stderr (hidden when stderr is not a terminal), plus log lines.
struct Bars {
    bar: Option<ProgressBar>,
}

impl Progress for Bars {
    fn stage(&mut self, name: &str, total: u64) {
        if let Some(b) = self.bar.take() {
            b.finish();
        }
        let b = ProgressBar::new(total);
        b.set_style(
            ProgressStyle::with_template(
                "{prefix:>24} [{elapsed_precise}] {wide_bar} {pos}/{len} {msg}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        b.set_prefix(name.to_string());
        tracing::info!(stage = name, total, "stage");
        self.bar = Some(b);
    }
    fn update(&mut self, done: u64, message: &str) {
        if let Some(b) = &self.bar {
            b.set_position(done);
            b.set_message(message.to_string());
        }
    }
    fn log(&mut self, line: &str) {
        match &self.bar {
            Some(b) => b.suspend(|| tracing::info!("{line}")),
            None => tracing::info!("{line}"),
        }
    }
}

/// Runs `aviary train`.
pub fn run(args: TrainArgs) -> anyhow::Result<()> {
    let TrainTask::Orchard(a) = args.task;
    let cfg: OrchardTrainConfig = match &a.config {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .map_err(|e| UsageError(format!("--config {}: {e}", p.display())))?;
            serde_json::from_str(&text)
                .map_err(|e| UsageError(format!("--config {}: {e}", p.display())))?
        }
        None => OrchardTrainConfig::default(),
    };
    cfg.validate().map_err(UsageError::from)?;
    if a.print_config {
        println!("{}", serde_json::to_string_pretty(&cfg).context("config")?);
        return Ok(());
    }
    let out = a.out.ok_or_else(|| UsageError("--out: required".into()))?;
    let (device, label) = aviary_learners::device::select(a.device.as_deref())
        .map_err(|e| UsageError(format!("--device: {e}")))?;
    tracing::info!(device = label, out = %out.display(), "training orchard");
    let mut bars = Bars { bar: None };
    let report = train_orchard(&cfg, &out, &device, &mut bars).map_err(super::learn_error)?;
    if let Some(b) = bars.bar.take() {
        b.finish();
    }
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&report).context("report")?
        );
    } else {
        println!(
            "{}\nsegmenter IoU {:?}; held-out cross-entropy {:.3} nats; {} samples; {} DAgger rounds; {:.0} s",
            report.eval.markdown(),
            report.segmenter_iou,
            report.held_out.cross_entropy,
            report.samples,
            report.dagger_rounds,
            report.seconds
        );
    }
    Ok(())
}
