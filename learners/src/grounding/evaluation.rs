//! The few-shot grounding evaluation that `grounding` jobs and `aviary eval grounding`
//! share: saved grounding networks, only read (their files' checksums before and after must
//! agree: adding an object to the database never changes a network), grounded through an
//! object database on fresh AR frames and, optionally, along oracle instruction flights.

use std::path::Path;

use aviary_proto::WorldKind;
use aviary_proto::world::LandmarkSet;
use aviary_sim::episode::vision::VisionConfig;
use aviary_sim::object_database::ObjectDatabase;
use aviary_sim::render::Renderer;
use aviary_sim::render::ar::ArConfig;

use super::flights::{FlightGroundingMetrics, GroundedFlight, flight_vision, grounded_flights};
use super::grounder::EmbeddedDatabase;
use super::models::{GroundingModels, model_checksums};
use super::training::{GroundingMetrics, ar_frames, evaluate};
use crate::LearnError;
use crate::device::Device;
use crate::pipeline::Progress;

/// What a grounding evaluation shows the networks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundingEvalConfig {
    /// The world the AR frames are composited into.
    pub world: WorldKind,
    /// Which objects the frames and the flights' arenas hold.
    pub landmarks: LandmarkSet,
    /// AR frames to ground.
    pub frames: usize,
    /// Oracle instruction flights to fly and ground at every step (0: none).
    pub flights: usize,
    /// Seed of the frames and of the flights' layouts.
    pub seed: u64,
}

/// What a grounding evaluation found.
#[derive(Debug, Clone)]
pub struct GroundingEvaluation {
    /// Snapshot id of the object database it grounded through.
    pub snapshot: String,
    /// On the AR frames.
    pub frames: GroundingMetrics,
    /// The flights (empty when none were asked for).
    pub flown: Vec<GroundedFlight>,
    /// Along the flights.
    pub flights: FlightGroundingMetrics,
    /// `(file, SHA-256)` of every network file, read after the evaluation.
    pub model_checksums: Vec<(String, String)>,
    /// The camera the flights saw through (the networks' frame size).
    pub vision: VisionConfig,
}

/// Evaluates the networks saved in `models_dir` with `database` as `cfg` says. Fails if a
/// network file changed meanwhile; stops with [`LearnError::Cancelled`] when `progress`
/// asks between the frames and the flights.
pub fn evaluate_grounding(
    models_dir: &Path,
    database: &ObjectDatabase,
    cfg: &GroundingEvalConfig,
    renderer: &mut Renderer,
    device: &Device,
    progress: &mut dyn Progress,
) -> Result<GroundingEvaluation, LearnError> {
    let before = model_checksums(models_dir)?;
    let models = GroundingModels::load(models_dir, device)?;
    let embedded = EmbeddedDatabase::new(&models, database, device)?;
    progress.log(&format!(
        "object database {}: {} objects",
        embedded.snapshot,
        database.len()
    ));
    let size = models.frame_size();
    let mut ar = ArConfig {
        world: cfg.world,
        landmark_set: cfg.landmarks,
        ..ArConfig::default()
    };
    ar.intrinsics.width = size.width as u32;
    ar.intrinsics.height = size.height as u32;
    let frames = ar_frames(renderer, &ar, cfg.seed, cfg.frames, progress)?;
    let frame_metrics = evaluate(&models, &embedded, &frames, device)?;
    if progress.cancelled() {
        return Err(LearnError::Cancelled);
    }
    let flown = if cfg.flights > 0 {
        grounded_flights(
            &models,
            &embedded,
            database,
            cfg.landmarks,
            cfg.seed,
            cfg.flights,
            renderer,
            device,
        )?
    } else {
        Vec::new()
    };
    let after = model_checksums(models_dir)?;
    if after != before {
        return Err(LearnError::Checkpoint {
            path: models_dir.display().to_string(),
            problem: "a network file changed during the evaluation".into(),
        });
    }
    Ok(GroundingEvaluation {
        snapshot: embedded.snapshot.clone(),
        frames: frame_metrics,
        flights: FlightGroundingMetrics::of(&flown),
        flown,
        model_checksums: after,
        vision: flight_vision(&models),
    })
}
