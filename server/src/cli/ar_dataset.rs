//! `aviary ar-dataset`.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use aviary_proto::WorldKind;
use aviary_proto::world::LandmarkSet;
use aviary_sim::render::Renderer;
use aviary_sim::render::ar::{ArConfig, write_dataset};

use super::{UsageError, parse_world};

/// Arguments of `aviary ar-dataset`.
#[derive(Debug, Args)]
pub struct ArDatasetArgs {
    /// Arena whose landmarks are composited: arena-cage or arena-large.
    #[arg(long, value_parser = parse_world)]
    world: WorldKind,
    /// Number of images.
    #[arg(long)]
    n: u64,
    /// Output directory (images/, masks/, backgrounds/, index.json).
    #[arg(long)]
    out: PathBuf,
    /// Directory of PNG/JPEG background photos (default: frames rendered in empty worlds).
    #[arg(long)]
    backgrounds: Option<PathBuf>,
    /// First sample seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Most objects per image.
    #[arg(long, default_value_t = 3)]
    max_objects: usize,
    /// Which objects: catalogue (the world's catalogue prefix), seen (that and the novel
    /// objects of the few-shot training split) or unseen (the held-out novel objects).
    #[arg(long, default_value = "catalogue", value_parser = parse_landmark_set)]
    landmarks: LandmarkSet,
}

/// Parses `--landmarks`.
pub(super) fn parse_landmark_set(s: &str) -> Result<LandmarkSet, String> {
    match s {
        "catalogue" => Ok(LandmarkSet::Catalogue),
        "seen" => Ok(LandmarkSet::Seen),
        "unseen" => Ok(LandmarkSet::Unseen),
        _ => Err(format!("{s:?}: expected catalogue, seen or unseen")),
    }
}

/// Runs `aviary ar-dataset`.
pub fn run(a: ArDatasetArgs) -> anyhow::Result<()> {
    if !a.world.is_arena() {
        return Err(UsageError("--world: augmented-reality data composites arena landmarks (arena-cage or arena-large)".into()).into());
    }
    if a.n == 0 || a.n > 10_000_000 {
        return Err(UsageError("--n: must be between 1 and 10000000".into()).into());
    }
    if a.max_objects == 0 || a.max_objects > 8 {
        return Err(UsageError("--max-objects: must be 1..=8".into()).into());
    }
    let mut backgrounds = Vec::new();
    if let Some(dir) = &a.backgrounds {
        let entries = std::fs::read_dir(dir)
            .map_err(|e| UsageError(format!("--backgrounds {}: {e}", dir.display())))?;
        for e in entries.flatten() {
            let p = e.path();
            let ext = p
                .extension()
                .and_then(|x| x.to_str())
                .map(str::to_lowercase);
            if matches!(ext.as_deref(), Some("png" | "jpg" | "jpeg")) {
                backgrounds.push(p);
            }
        }
        backgrounds.sort();
        if backgrounds.is_empty() {
            return Err(UsageError(format!(
                "--backgrounds {}: no .png or .jpg files",
                dir.display()
            ))
            .into());
        }
    }
    let config = ArConfig {
        world: a.world,
        landmark_set: a.landmarks,
        objects: (1, a.max_objects),
        backgrounds,
        ..ArConfig::default()
    };
    let mut renderer = Renderer::new().context("creating the renderer")?;
    let index = write_dataset(&mut renderer, &config, &a.out, a.n, a.seed)?;
    let objects: usize = index
        .samples
        .iter()
        .map(|s| s.objects.iter().filter(|o| o.pixels > 0).count())
        .sum();
    println!(
        "{}",
        serde_json::json!({"images": index.samples.len(), "objects": objects, "out": a.out, "index": a.out.join("index.json")})
    );
    Ok(())
}
