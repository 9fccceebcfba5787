//! `aviary render`.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use aviary_proto::{EpisodeSpec, OrchardScenario, PolicySpec, WorldKind, WorldSpec};
use aviary_sim::episode::Episode;
use aviary_sim::render::{Camera, Intrinsics, Mount, Randomisation, Renderer, Scene};

use super::{UsageError, parse_scenario, parse_world, sim_error};

/// Arguments of `aviary render`.
#[derive(Debug, Args)]
pub struct RenderArgs {
    /// World: arena-cage, arena-large or orchard.
    #[arg(long, value_parser = parse_world)]
    world: WorldKind,
    /// Orchard scenario: head-on, hidden or no-fruit.
    #[arg(long, value_parser = parse_scenario)]
    scenario: Option<OrchardScenario>,
    /// Episode seed (layout, task, start pose and scene randomisation).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// First-person RGB image (PNG) from the episode's start pose.
    #[arg(long)]
    out: PathBuf,
    /// Instance mask: 16-bit PNG of object ids (0 = sky).
    #[arg(long)]
    mask: Option<PathBuf>,
    /// The mask coloured by class, for looking at (PNG).
    #[arg(long)]
    mask_colour: Option<PathBuf>,
    /// Planar depth: 16-bit PNG in millimetres (0 = no surface).
    #[arg(long)]
    depth: Option<PathBuf>,
    /// Top-down orthographic map of the world (PNG).
    #[arg(long)]
    top_down: Option<PathBuf>,
    /// Image width, pixels.
    #[arg(long, default_value_t = 128)]
    width: u32,
    /// Image height, pixels.
    #[arg(long, default_value_t = 96)]
    height: u32,
    /// Horizontal field of view, degrees.
    #[arg(long, default_value_t = 84.0)]
    hfov_deg: f64,
    /// Width of the top-down map, pixels.
    #[arg(long, default_value_t = 512)]
    map_width: u32,
    /// Render the world's own colours and default lighting (no domain randomisation).
    #[arg(long)]
    no_randomisation: bool,
}

/// Runs `aviary render`.
pub fn run(a: RenderArgs) -> anyhow::Result<()> {
    if a.scenario.is_some() && a.world != WorldKind::Orchard {
        return Err(UsageError("--scenario: only the orchard world has scenarios".into()).into());
    }
    if a.width == 0 || a.height == 0 || a.width > 8192 || a.height > 8192 {
        return Err(UsageError("--width/--height: must be 1..=8192 pixels".into()).into());
    }
    if !(a.hfov_deg > 1.0 && a.hfov_deg < 179.0) {
        return Err(UsageError("--hfov-deg: must be between 1 and 179 degrees".into()).into());
    }
    if a.map_width == 0 || a.map_width > 8192 {
        return Err(UsageError("--map-width: must be 1..=8192 pixels".into()).into());
    }
    let world = WorldSpec {
        scenario: a.scenario.unwrap_or_default(),
        ..WorldSpec::preset(a.world)
    };
    let episode =
        Episode::new(&EpisodeSpec::new(world, a.seed, PolicySpec::Expert)).map_err(sim_error)?;
    let rand = if a.no_randomisation {
        Randomisation::none()
    } else {
        Randomisation::default()
    };
    let scene = Scene::new(episode.task().world(), a.seed, &rand);
    let intrinsics = Intrinsics {
        width: a.width,
        height: a.height,
        hfov_rad: a.hfov_deg.to_radians(),
    };
    let camera = episode.camera(intrinsics, &Mount::default());
    let mut renderer = Renderer::new().context("creating the renderer")?;
    let frame = renderer.render_one(&scene, camera)?;
    frame.save_rgb(&a.out)?;
    if let Some(p) = &a.mask {
        frame.save_ids(p)?;
    }
    if let Some(p) = &a.mask_colour {
        frame
            .class_image(&scene)
            .save(p)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    if let Some(p) = &a.depth {
        frame.save_depth_mm(p)?;
    }
    if let Some(p) = &a.top_down {
        let w = episode.task().world();
        let map = Camera::top_down(a.map_width, w.bounds_min, w.bounds_max, 60.0);
        renderer.render_one(&scene, map)?.save_rgb(p)?;
    }
    let device = renderer.device();
    println!(
        "{}",
        serde_json::json!({
            "out": a.out,
            "width": a.width,
            "height": a.height,
            "adapter": device.adapter_name(),
            "backend": device.backend_name(),
            "objects": episode.task().world().objects.len(),
        })
    );
    Ok(())
}
