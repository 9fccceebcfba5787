//! A `grounding` job's settings: train the grounding networks (or take those of an earlier
//! grounding job), then evaluate them with the server's object database as it is when the
//! job runs — on AR frames and along rendered instruction flights, which are logged with the
//! grounding channels.

use serde::{Deserialize, Serialize};

use aviary_proto::FieldError;
use aviary_proto::world::LandmarkSet;

use super::training::GroundingTrainConfig;

/// The job's config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
#[schema(default)]
pub struct GroundingJobConfig {
    /// Training of the networks (not used when the job starts from another grounding job,
    /// whose networks it evaluates unchanged).
    pub train: GroundingTrainConfig,
    /// The objects of the evaluation's AR frames and arenas: `unseen` (the held-out
    /// objects, which the database must hold for them to be grounded), `seen` or
    /// `catalogue`.
    pub landmarks: LandmarkSet,
    /// AR frames of the evaluation.
    #[schema(minimum = 1, maximum = 2000)]
    pub eval_frames: usize,
    /// Instruction flights (the carrot oracle) grounded at every step and logged.
    #[schema(minimum = 1, maximum = 20)]
    pub flights: usize,
}

impl Default for GroundingJobConfig {
    fn default() -> Self {
        Self {
            train: GroundingTrainConfig::default(),
            landmarks: LandmarkSet::Unseen,
            eval_frames: 100,
            flights: 4,
        }
    }
}

impl GroundingJobConfig {
    /// Checks the settings, naming the first bad field.
    pub fn validate(&self) -> Result<(), FieldError> {
        self.train
            .validate()
            .map_err(|e| FieldError::new(format!("train.{}", e.field), e.problem))?;
        if !(1..=2000).contains(&self.eval_frames) {
            return Err(FieldError::new("eval_frames", "must be between 1 and 2000"));
        }
        if !(1..=20).contains(&self.flights) {
            return Err(FieldError::new("flights", "must be between 1 and 20"));
        }
        Ok(())
    }
}
