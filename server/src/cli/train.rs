//! `aviary train orchard|pvn2|grounding --config FILE.json --out DIR`: a task's learner end to end,
//! resumable from DIR. Orchard: teacher data, segmenter, imitation, DAgger, evaluation. PVN2:
//! oracle flights, Stage 1, Stage 2 (behaviour cloning), closed-loop evaluation against the
//! oracle and the instruction-blind baseline. Grounding: AR frames, the objectness segmenter,
//! the crop and phrase embeddings, evaluation on held-out objects.

use std::path::PathBuf;

use anyhow::Context;
use aviary_learners::grounding::training::{GroundingTrainConfig, train_grounding};
use aviary_learners::orchard::seeds::train_orchard_seeds;
use aviary_learners::orchard::{OrchardTrainConfig, train_orchard};
use aviary_learners::pipeline::Progress;
use aviary_learners::pvn::config::Pvn2TrainConfig;
use aviary_learners::runs::pvn2::train_pvn2_from;
use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use serde::de::DeserializeOwned;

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
    Orchard(TaskArgs),
    /// Train the PVN2 instruction-following policy (oracle data, Stage 1 visitation
    /// prediction, Stage 2 control by behaviour cloning).
    Pvn2(TaskArgs),
    /// Train the few-shot grounding networks (objectness segmenter, crop and phrase
    /// embeddings) on AR frames and the built-in objects; evaluated on held-out objects
    /// added to the database without retraining.
    Grounding(TaskArgs),
}

#[derive(Debug, Args)]
struct TaskArgs {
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
    /// PVN2 only: start from the finished run in this directory (its oracle flights and its
    /// Stage 1 checkpoint, optimiser included), e.g. SuReAL after a supervised run. The
    /// configs must agree on the seed, world, vision, data and Stage 1 networks.
    #[arg(long, value_name = "DIR")]
    start_from: Option<PathBuf>,
    /// Orchard only: train once per seed (comma-separated, e.g. `1,2,3`; the config's
    /// `seed` is replaced) into `OUT/seed-N/`, then report every metric's mean, min and max
    /// over the seeds (`OUT/seeds.json`, `OUT/seeds.md`).
    #[arg(long, value_delimiter = ',', value_name = "N,N,...")]
    seeds: Option<Vec<u64>>,
}

/// Progress bars on stderr (hidden when stderr is not a terminal), plus log lines.
pub(super) struct Bars {
    bar: Option<ProgressBar>,
}

impl Bars {
    /// No bar yet.
    pub(super) fn new() -> Self {
        Self { bar: None }
    }

    /// Finishes the current bar.
    pub(super) fn finish(&mut self) {
        if let Some(b) = self.bar.take() {
            b.finish();
        }
    }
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

/// The configuration of `--config` (defaults without it).
fn read_config<C: DeserializeOwned + Default>(path: Option<&PathBuf>) -> Result<C, UsageError> {
    let Some(p) = path else {
        return Ok(C::default());
    };
    let text = std::fs::read_to_string(p)
        .map_err(|e| UsageError(format!("--config {}: {e}", p.display())))?;
    let de = &mut serde_json::Deserializer::from_str(&text);
    serde_path_to_error::deserialize(de).map_err(|e| {
        UsageError(format!(
            "--config {}: {}: {}",
            p.display(),
            e.path(),
            e.inner()
        ))
    })
}

/// Runs `aviary train`.
pub fn run(args: TrainArgs) -> anyhow::Result<()> {
    match args.task {
        TrainTask::Orchard(a) => orchard(a),
        TrainTask::Pvn2(a) => pvn2(a),
        TrainTask::Grounding(a) => grounding(a),
    }
}

fn device(a: &TaskArgs) -> Result<aviary_learners::device::Device, UsageError> {
    aviary_learners::device::select(a.device.as_deref())
        .map(|(d, label)| {
            tracing::info!(device = label, "learner device");
            d
        })
        .map_err(|e| UsageError(format!("--device: {e}")))
}

/// What every task's training needs: its config (validated), the output directory and the
/// device; `None` when `--print-config` printed the config instead.
fn prepare<C>(
    a: &TaskArgs,
    validate: impl Fn(&C) -> Result<(), aviary_proto::FieldError>,
) -> anyhow::Result<Option<(C, PathBuf, aviary_learners::device::Device)>>
where
    C: DeserializeOwned + Default + serde::Serialize,
{
    let cfg: C = read_config(a.config.as_ref())?;
    validate(&cfg).map_err(UsageError::from)?;
    if a.print_config {
        println!("{}", serde_json::to_string_pretty(&cfg).context("config")?);
        return Ok(None);
    }
    let out = a
        .out
        .clone()
        .ok_or_else(|| UsageError("--out: required".into()))?;
    let device = device(a)?;
    tracing::info!(out = %out.display(), "training");
    Ok(Some((cfg, out, device)))
}

/// Refuses `--seeds` for the tasks without it.
fn no_seeds(a: &TaskArgs) -> Result<(), UsageError> {
    match a.seeds {
        Some(_) => Err(UsageError(
            "--seeds: only `aviary train orchard` trains several seeds".into(),
        )),
        None => Ok(()),
    }
}

fn pvn2(a: TaskArgs) -> anyhow::Result<()> {
    no_seeds(&a)?;
    let Some((cfg, out, device)) = prepare(&a, Pvn2TrainConfig::validate)? else {
        return Ok(());
    };
    let mut bars = Bars::new();
    let report = train_pvn2_from(&cfg, &out, a.start_from.as_deref(), &device, &mut bars)
        .map_err(super::learn_error)?;
    bars.finish();
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&report).context("report")?
        );
    } else {
        println!("{}\n{:.0} s", report.markdown(), report.seconds);
    }
    Ok(())
}

fn grounding(a: TaskArgs) -> anyhow::Result<()> {
    if a.start_from.is_some() {
        return Err(UsageError(
            "--start-from: only `aviary train pvn2` starts from another run".into(),
        )
        .into());
    }
    no_seeds(&a)?;
    let Some((cfg, out, device)) = prepare(&a, GroundingTrainConfig::validate)? else {
        return Ok(());
    };
    let mut renderer = aviary_sim::render::Renderer::new().context("renderer")?;
    let mut bars = Bars::new();
    let report = train_grounding(&cfg, &out, &mut renderer, &device, &mut bars)
        .map_err(super::learn_error)?;
    bars.finish();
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

fn orchard(a: TaskArgs) -> anyhow::Result<()> {
    if a.start_from.is_some() {
        return Err(UsageError(
            "--start-from: only `aviary train pvn2` starts from another run".into(),
        )
        .into());
    }
    let Some((cfg, out, device)) = prepare(&a, OrchardTrainConfig::validate)? else {
        return Ok(());
    };
    if let Some(seeds) = &a.seeds {
        return orchard_seeds(&cfg, seeds, &out, &device, a.json);
    }
    let mut bars = Bars::new();
    let report = train_orchard(&cfg, &out, &device, &mut bars).map_err(super::learn_error)?;
    bars.finish();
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

fn orchard_seeds(
    cfg: &OrchardTrainConfig,
    seeds: &[u64],
    out: &std::path::Path,
    device: &aviary_learners::device::Device,
    json: bool,
) -> anyhow::Result<()> {
    let mut unique = seeds.to_vec();
    unique.sort_unstable();
    unique.dedup();
    if seeds.is_empty() || unique.len() != seeds.len() {
        return Err(UsageError("--seeds: needs distinct seeds, e.g. 1,2,3".into()).into());
    }
    let mut bars = Bars::new();
    let summary =
        train_orchard_seeds(cfg, seeds, out, device, &mut bars).map_err(super::learn_error)?;
    bars.finish();
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&summary).context("report")?
        );
    } else {
        println!("{}", summary.markdown());
    }
    Ok(())
}
