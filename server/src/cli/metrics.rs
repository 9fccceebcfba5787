//! `aviary metrics`.

use std::path::PathBuf;

use clap::Args;

use aviary_proto::metrics::PathsFile;
use aviary_sim::metrics::score_paths;

use super::UsageError;

/// Arguments of `aviary metrics`.
#[derive(Debug, Args)]
pub struct MetricsArgs {
    /// JSON file: `{"world_size": m, "episodes": [{"path": [[x,y],...], "gt": [[x,y],...], "goal_visible": bool}]}`.
    #[arg(long)]
    paths: PathBuf,
}

/// Runs `aviary metrics`.
pub fn run(a: MetricsArgs) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(&a.paths)
        .map_err(|e| UsageError(format!("--paths {}: {e}", a.paths.display())))?;
    let file: PathsFile = serde_json::from_str(&text)
        .map_err(|e| UsageError(format!("{}: {e}", a.paths.display())))?;
    let report = score_paths(&file).map_err(UsageError::from)?;
    println!("{}", serde_json::to_string(&report)?);
    Ok(())
}
