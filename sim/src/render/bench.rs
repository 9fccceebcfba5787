//! Rendering throughput measurement behind `aviary bench render`.

use std::time::Instant;

use serde::{Deserialize, Serialize};

use aviary_proto::{EpisodeSpec, OrchardScenario, PolicySpec, WorldKind, WorldSpec};

use crate::episode::Episode;
use crate::error::SimError;

use super::{Camera, Intrinsics, Mount, Randomisation, RenderError, Renderer, Scene, ViewRequest};

/// Results, as printed by `aviary bench render --json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RenderBenchReport {
    /// 128x96 RGB + mask + depth frames per second of orchard views, one view per submission.
    pub frames_per_s_batch1: f64,
    /// Orchard frames per second with 64 views per submission, two submissions in flight.
    pub frames_per_s_batch64: f64,
    /// The adapter's name.
    pub adapter: String,
    /// The backend (`vulkan`, `gl`, ...).
    pub backend: String,
    /// Arena-cage frames per second, 64 views per submission.
    pub arena_cage_frames_per_s_batch64: f64,
    /// Mean instances drawn per orchard view after culling.
    pub instances_per_view: f64,
}

/// Errors of the benchmark.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// Building the episodes failed.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// Rendering failed.
    #[error(transparent)]
    Render(#[from] RenderError),
}

/// Scenes and start cameras of 64 episodes of `kind`.
fn start_views(kind: WorldKind) -> Result<(Vec<Scene>, Vec<Camera>), SimError> {
    let mut scenes = Vec::new();
    let mut cameras = Vec::new();
    for i in 0..64u64 {
        let world = match kind {
            WorldKind::Orchard => WorldSpec::orchard(if i % 2 == 0 {
                OrchardScenario::HeadOn
            } else {
                OrchardScenario::Hidden
            }),
            k => WorldSpec::preset(k),
        };
        let ep = Episode::new(&EpisodeSpec::new(world, i, PolicySpec::Expert))?;
        cameras.push(ep.camera(Intrinsics::default(), &Mount::default()));
        scenes.push(Scene::new(ep.task().world(), i, &Randomisation::default()));
    }
    Ok((scenes, cameras))
}

/// Frames per second rendering `views` as one batch, two batches in flight.
fn batched(
    renderer: &mut Renderer,
    views: &[ViewRequest<'_>],
    seconds: f64,
) -> Result<f64, RenderError> {
    renderer.render(views)?;
    let t0 = Instant::now();
    let mut frames = 0usize;
    let mut pending = Some(renderer.submit(views)?);
    while t0.elapsed().as_secs_f64() < seconds {
        let next = renderer.submit(views)?;
        if let Some(p) = pending.replace(next) {
            frames += renderer.wait(p)?.len();
        }
    }
    if let Some(p) = pending.take() {
        frames += renderer.wait(p)?.len();
    }
    Ok(frames as f64 / t0.elapsed().as_secs_f64())
}

/// Renders first-person views of 64 orchard and 64 arena-cage episodes at their start poses,
/// for at least `seconds` per measurement.
pub fn bench_render(seconds: f64) -> Result<RenderBenchReport, BenchError> {
    let mut renderer = Renderer::new()?;
    let (scenes, cameras) = start_views(WorldKind::Orchard)?;
    let views: Vec<ViewRequest<'_>> = scenes
        .iter()
        .zip(&cameras)
        .map(|(scene, &camera)| ViewRequest { scene, camera })
        .collect();
    let instances_per_view = renderer.instances_drawn(&views) as f64 / views.len() as f64;

    renderer.render(&views[..1])?;
    let t0 = Instant::now();
    let mut frames = 0usize;
    while t0.elapsed().as_secs_f64() < seconds {
        let i = frames % views.len();
        frames += renderer.render(&views[i..i + 1])?.len();
    }
    let batch1 = frames as f64 / t0.elapsed().as_secs_f64();
    let batch64 = batched(&mut renderer, &views, seconds)?;

    let (cage_scenes, cage_cameras) = start_views(WorldKind::ArenaCage)?;
    let cage: Vec<ViewRequest<'_>> = cage_scenes
        .iter()
        .zip(&cage_cameras)
        .map(|(scene, &camera)| ViewRequest { scene, camera })
        .collect();
    let cage64 = batched(&mut renderer, &cage, seconds)?;

    let info = renderer.device();
    Ok(RenderBenchReport {
        frames_per_s_batch1: batch1,
        frames_per_s_batch64: batch64,
        adapter: info.adapter_name().to_string(),
        backend: info.backend_name(),
        arena_cage_frames_per_s_batch64: cage64,
        instances_per_view,
    })
}
