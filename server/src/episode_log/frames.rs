//! First-person frames of a recorded episode, re-rendered from its poses.
//!
//! Rendering is deterministic (the scene is rebuilt from the episode's seed with the same
//! randomisation), so frames need not be kept while the episode flies: a log can be written
//! for any recorded episode afterwards.

use aviary_proto::EpisodeRecord;
use aviary_sim::episode::Episode;
use aviary_sim::episode::vision::VisionConfig;
use aviary_sim::math::quat_from_ypr;
use aviary_sim::render::{Camera, Frame, Renderer, Scene, ViewRequest, class_colour};

use super::EpisodeLogError;

/// Views rendered per batch (bounded so a long episode never holds every view at once).
const BATCH: usize = 32;

/// One logged frame: the camera image and its class-coloured mask at sim time `t`.
#[derive(Debug, Clone, PartialEq)]
pub struct LoggedFrame {
    /// Sim time, seconds.
    pub t: f64,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// RGB8, row-major from the top-left pixel.
    pub rgb: Vec<u8>,
    /// Class colours (RGB8) per pixel: the segmentation the renderer knows exactly.
    pub mask: Vec<u8>,
}

impl LoggedFrame {
    /// `frame` of `scene` at sim time `t`, with its class-coloured mask.
    pub fn from_frame(t: f64, frame: &Frame, scene: &Scene) -> Self {
        logged(t, frame, scene)
    }
}

fn logged(t: f64, frame: &Frame, scene: &Scene) -> LoggedFrame {
    LoggedFrame {
        t,
        width: frame.width,
        height: frame.height,
        rgb: frame.rgb.clone(),
        mask: frame
            .ids
            .iter()
            .flat_map(|&id| class_colour(scene.class_of(id)))
            .collect(),
    }
}

/// Renders the first-person view at every `every`-th trajectory sample of `record` (at most
/// `max_frames` frames, evenly thinned beyond that), with `vision`'s camera and randomisation.
pub fn render_frames(
    record: &EpisodeRecord,
    vision: &VisionConfig,
    renderer: &mut Renderer,
    every: usize,
    max_frames: usize,
) -> Result<Vec<LoggedFrame>, EpisodeLogError> {
    let episode = Episode::new(&record.spec)?;
    let scene = Scene::new(
        episode.task().world(),
        record.spec.seed,
        &vision.randomisation,
    );
    let mut picked: Vec<_> = record.trajectory.iter().step_by(every.max(1)).collect();
    if max_frames > 0 && picked.len() > max_frames {
        let n = picked.len();
        picked = (0..max_frames)
            .map(|i| picked[i * n / max_frames])
            .collect();
    }
    let mut out = Vec::with_capacity(picked.len());
    for chunk in picked.chunks(BATCH) {
        let views: Vec<ViewRequest<'_>> = chunk
            .iter()
            .map(|s| {
                let p = s.pose;
                let camera = Camera::on_body(
                    vision.intrinsics,
                    &vision.mount,
                    glam_vec(p.position),
                    quat_from_ypr(p.yaw, p.pitch, p.roll),
                );
                ViewRequest {
                    scene: &scene,
                    camera,
                }
            })
            .collect();
        let frames = renderer.render(&views)?;
        out.extend(
            chunk
                .iter()
                .zip(&frames)
                .map(|(s, f)| logged(s.t, f, &scene)),
        );
    }
    Ok(out)
}

fn glam_vec(p: [f64; 3]) -> aviary_sim::math::DVec3 {
    aviary_sim::math::DVec3::from_array(p)
}
