//! Rendering throughput measurement behind `aviary bench render`.

use std::time::Instant;

use serde::{Deserialize, Serialize};

use aviary_proto::{EpisodeSpec, OrchardScenario, PolicySpec, WorldSpec};

use crate::episode::Episode;
use crate::error::SimError;

use super::{Camera, Intrinsics, Mount, Randomisation, RenderError, Renderer, Scene, ViewRequest};

/// Results, as printed by `aviary bench render --json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RenderBenchReport {
    /// 128x96 RGB + mask + depth frames per second, one view per submission.
    pub frames_per_s_batch1: f64,
    /// Frames per second with 64 views per submission, two submissions in flight.
    pub frames_per_s_batch64: f64,
    /// The adapter's name.
    pub adapter: String,
    /// The backend (`vulkan`, `gl`, ...).
    pub backend: String,
    /// Mean instances drawn per view after culling.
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

/// Renders first-person views of 64 orchard episodes for at least `seconds` per measurement.
pub fn bench_render(seconds: f64) -> Result<RenderBenchReport, BenchError> {
    let mut renderer = Renderer::new()?;
    let mut scenes = Vec::new();
    let mut cameras = Vec::new();
    for i in 0..64u64 {
        let scenario = if i % 2 == 0 {
            OrchardScenario::HeadOn
        } else {
            OrchardScenario::Hidden
        };
        let ep = Episode::new(&EpisodeSpec::new(
            WorldSpec::orchard(scenario),
            i,
            PolicySpec::Expert,
        ))?;
        let s = ep.quadrotor().state();
        cameras.push(Camera::on_body(
            Intrinsics::default(),
            &Mount::default(),
            s.position,
            s.attitude,
        ));
        scenes.push(Scene::new(ep.task().world(), i, &Randomisation::default()));
    }
    let views: Vec<ViewRequest<'_>> = scenes
        .iter()
        .zip(&cameras)
        .map(|(scene, &camera)| ViewRequest { scene, camera })
        .collect();
    let instances_per_view = renderer.instances_drawn(&views) as f64 / views.len() as f64;

    // Warm-up (pipeline compilation, allocations).
    renderer.render(&views[..1])?;
    renderer.render(&views)?;

    let t0 = Instant::now();
    let mut frames = 0usize;
    while t0.elapsed().as_secs_f64() < seconds {
        let f = renderer.render(&views[frames % views.len()..frames % views.len() + 1])?;
        frames += f.len();
    }
    let batch1 = frames as f64 / t0.elapsed().as_secs_f64();

    let t0 = Instant::now();
    let mut frames = 0usize;
    let mut pending = Some(renderer.submit(&views)?);
    while t0.elapsed().as_secs_f64() < seconds {
        let next = renderer.submit(&views)?;
        if let Some(p) = pending.replace(next) {
            frames += renderer.wait(p)?.len();
        }
    }
    if let Some(p) = pending.take() {
        frames += renderer.wait(p)?.len();
    }
    let batch64 = frames as f64 / t0.elapsed().as_secs_f64();
    let info = renderer.device();
    Ok(RenderBenchReport {
        frames_per_s_batch1: batch1,
        frames_per_s_batch64: batch64,
        adapter: info.adapter_name().to_string(),
        backend: info.backend_name(),
        instances_per_view,
    })
}
