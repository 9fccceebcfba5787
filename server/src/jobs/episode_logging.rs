//! A job's episode logs: MCAP files re-rendered from episode records, the `episode` events
//! that announce them, and the `result` event that ends a training job.

use aviary_proto::events::JobEvent;
use aviary_sim::episode::vision::VisionConfig;
use aviary_sim::render::Renderer;

use super::hub::JobContext;
use super::job_error::JobError;
use crate::episode_log::{LogExtras, render_frames, write_mcap_with_extras};
use crate::storage::now;

/// The end of a training job: logs its final episodes (`(record, extra channels)`, numbered in
/// order) as MCAP with an `episode` event each, then emits the report as the `result` event.
pub(crate) fn finish_training_job<R: serde::Serialize>(
    ctx: &JobContext,
    episodes: &[(aviary_proto::EpisodeRecord, LogExtras)],
    vision: &VisionConfig,
    report: &R,
) -> Result<(), JobError> {
    let dir = ctx.dir.join("episodes");
    std::fs::create_dir_all(&dir)
        .map_err(|e| JobError::Failed(format!("{}: {e}", dir.display())))?;
    let mut renderer = Renderer::new().map_err(|e| JobError::Failed(e.to_string()))?;
    for (i, (rec, extras)) in episodes.iter().enumerate() {
        log_episode_with_extras(
            &mut renderer,
            rec,
            vision,
            extras,
            &dir.join(format!("{i:06}.mcap")),
        )?;
        ctx.emit(&JobEvent::Episode {
            index: i as u64,
            summary: Box::new(rec.summary.clone()),
            time: now(),
        });
    }
    let report_json = serde_json::to_value(report).map_err(|e| JobError::Failed(e.to_string()))?;
    ctx.emit(&JobEvent::Result {
        report: report_json,
        time: now(),
    });
    Ok(())
}

/// Most frames one episode log holds (longer episodes are thinned evenly).
const MAX_LOGGED_FRAMES: usize = 600;

/// Writes `rec` as an MCAP episode log at `path`, its frames re-rendered with `vision`.
pub(crate) fn log_episode(
    renderer: &mut Renderer,
    rec: &aviary_proto::EpisodeRecord,
    vision: &VisionConfig,
    path: &std::path::Path,
) -> Result<(), JobError> {
    log_episode_with_extras(renderer, rec, vision, &LogExtras::default(), path)
}

/// [`log_episode`] with extra channels (PVN2's predicted distributions, SuReAL's rewards).
pub(crate) fn log_episode_with_extras(
    renderer: &mut Renderer,
    rec: &aviary_proto::EpisodeRecord,
    vision: &VisionConfig,
    extras: &LogExtras,
    path: &std::path::Path,
) -> Result<(), JobError> {
    let failed = |e: crate::episode_log::EpisodeLogError| JobError::Failed(e.to_string());
    let frames = render_frames(rec, vision, renderer, 1, MAX_LOGGED_FRAMES).map_err(failed)?;
    write_mcap_with_extras(rec, &frames, vision, extras, path).map_err(failed)?;
    Ok(())
}

/// Writes an episode record as JSON, atomically.
pub(crate) fn write_record(
    path: &std::path::Path,
    rec: &aviary_proto::EpisodeRecord,
) -> Result<(), JobError> {
    let text = serde_json::to_string(rec).map_err(|e| JobError::Failed(e.to_string()))?;
    crate::storage::write_atomic(path, text.as_bytes()).map_err(|e| JobError::Failed(e.to_string()))
}
