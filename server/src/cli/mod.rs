//! Command-line interface.

mod ar_dataset;
mod bench;
mod episode;
mod eval;
mod eval_grounding;
mod eval_pvn2;
mod fly;
mod instructions;
mod metrics;
mod objects;
mod remote;
mod render;
mod serve;
mod train;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// aviary: headless quadcopter simulation and training.
#[derive(Debug, Parser)]
#[command(name = "aviary", version, about, long_about = None)]
struct Cli {
    /// Without a command, `aviary` runs `serve` with its defaults.
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the training server (the default command): HTTP API on --addr, data in --data-dir.
    Serve(serve::ServeArgs),
    /// Fly one episode and print its summary as JSON.
    Episode(episode::EpisodeArgs),
    /// Score flown paths against ground truth (success, EMD, nEMD, SEMD, stop distance).
    Metrics(metrics::MetricsArgs),
    /// Render a world's first-person view (RGB, instance mask, depth) and top-down map to PNG.
    Render(render::RenderArgs),
    /// Write an augmented-reality dataset: landmarks composited into first-person frames, with
    /// exact masks, boxes and a JSON index.
    ArDataset(ar_dataset::ArDatasetArgs),
    /// Generate an instruction set (layouts, instructions, ground-truth paths) as JSON.
    Instructions(instructions::InstructionsArgs),
    /// Measure throughput.
    Bench(bench::BenchArgs),
    /// Train a policy (`aviary train orchard --config FILE.json --out DIR`).
    Train(train::TrainArgs),
    /// Evaluate a trained policy (`aviary eval orchard|pvn2 --checkpoint DIR`) or the
    /// grounding networks (`aviary eval grounding --models DIR`).
    Eval(eval::EvalArgs),
    /// Submit a job spec (JSON) to a running server; prints the job.
    Submit(remote::SubmitArgs),
    /// List the job kinds (what `kind` a spec may name) with what each admits.
    Kinds(remote::KindsArgs),
    /// List a server's jobs.
    Jobs(remote::JobsArgs),
    /// Print a job's log; `--follow` streams it until the job ends.
    Logs(remote::LogsArgs),
    /// Fly a finished PVN2 job's policy live on a server: one line per decision, then the
    /// summary (`aviary fly --job ID --instruction TEXT`).
    Fly(fly::FlyArgs),
    /// Download a job's checkpoint (weights + config) or one of its episode logs.
    Download(remote::DownloadArgs),
    /// The few-shot object database: list, add or delete a server's objects; render a
    /// landmark's crops to add it.
    Objects(objects::ObjectsArgs),
}

/// An error the user can fix: printed as `error: <field>: <problem>`, exit code 2.
#[derive(Debug)]
pub struct UsageError(pub String);

impl std::fmt::Display for UsageError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for UsageError {}

impl From<aviary_proto::FieldError> for UsageError {
    fn from(e: aviary_proto::FieldError) -> Self {
        UsageError(e.to_string())
    }
}

/// Maps a simulator error to a usage error when the user caused it.
pub fn sim_error(e: aviary_sim::SimError) -> anyhow::Error {
    match e {
        aviary_sim::SimError::Invalid(f) => UsageError::from(f).into(),
        aviary_sim::SimError::Io { path, source } => UsageError(format!("{path}: {source}")).into(),
        other => other.into(),
    }
}

/// Maps a learner error to a usage error when the user's input caused it (a bad config, a
/// corrupt or foreign checkpoint or dataset).
pub fn learn_error(e: aviary_learners::LearnError) -> anyhow::Error {
    use aviary_learners::LearnError as L;
    match e {
        L::Invalid(f) => UsageError::from(f).into(),
        e @ (L::Checkpoint { .. } | L::Data { .. } | L::Device(_)) => {
            UsageError(e.to_string()).into()
        }
        other => other.into(),
    }
}

/// Parses arguments, runs the command and maps errors to exit codes.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli
        .command
        .unwrap_or(Command::Serve(serve::ServeArgs::default()))
    {
        Command::Serve(a) => serve::run(a),
        Command::Episode(a) => episode::run(a),
        Command::Metrics(a) => metrics::run(a),
        Command::Instructions(a) => instructions::run(a),
        Command::Render(a) => render::run(a),
        Command::ArDataset(a) => ar_dataset::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Train(a) => train::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Submit(a) => remote::submit(a),
        Command::Kinds(a) => remote::kinds(a),
        Command::Jobs(a) => remote::jobs(a),
        Command::Logs(a) => remote::logs(a),
        Command::Fly(a) => fly::run(a),
        Command::Download(a) => remote::download(a),
        Command::Objects(a) => objects::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            if e.downcast_ref::<UsageError>().is_some() {
                ExitCode::from(2)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}

/// Parses a world name (for clap).
pub fn parse_world(s: &str) -> Result<aviary_proto::WorldKind, String> {
    aviary_proto::WorldKind::parse(s).ok_or_else(|| {
        format!(
            "unknown world {s:?}; expected one of {}",
            aviary_sim::bench::world_names().join(", ")
        )
    })
}

/// Parses a scenario name (for clap).
pub fn parse_scenario(s: &str) -> Result<aviary_proto::OrchardScenario, String> {
    aviary_proto::OrchardScenario::parse(s)
        .ok_or_else(|| format!("unknown scenario {s:?}; expected head-on, hidden or no-fruit"))
}

/// Writes `text` to `path` atomically (see [`aviary_server::storage::write_atomic`]); a
/// failure is the user's to fix (a path they chose).
pub fn write_atomic(path: &std::path::Path, text: &str) -> anyhow::Result<()> {
    aviary_server::storage::write_atomic(path, text.as_bytes())
        .map_err(|e| UsageError(e.to_string()).into())
}
