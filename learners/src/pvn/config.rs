//! PVN2's training configuration (`aviary train pvn2 --config FILE.json`, the
//! `pvn2-supervised` job's `config`): every field has a default, so `{}` is the documented
//! default run (`examples/jobs/pvn2-supervised.json`).

use std::path::PathBuf;

use aviary_proto::{FieldError, WorldKind};
use aviary_sim::episode::vision::VisionConfig;
use serde::{Deserialize, Serialize};

use super::few_shot::Pvn2Grounding;
use super::stage1_config::Stage1Config;
use super::sureal_config::SurealConfig;
use crate::grounding::GroundingTrainConfig;
use crate::schemas::arena_world_schema;
use aviary_proto::world::{LandmarkSet, StartHeading};

/// Everything a PVN2 training run needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
#[schema(default)]
pub struct Pvn2TrainConfig {
    /// Seed of the whole run (episode seeds, shuffling, initial weights).
    pub seed: u64,
    /// The arena family the oracle flies and the evaluation uses (`arena-cage` or
    /// `arena-large`).
    #[schema(schema_with = arena_world_schema)]
    pub world: WorldKind,
    /// Camera and scene randomisation (drif's 128x96 at 84 degrees by default).
    pub vision: VisionConfig,
    /// Oracle demonstrations.
    pub data: OracleDataConfig,
    /// Stage 1's networks.
    pub stage1: Stage1Config,
    /// Stage 1's training.
    pub stage1_training: Stage1TrainConfig,
    /// Stage 2's behaviour cloning on the oracle's distributions (PVN2-BC).
    pub stage2_training: Stage2TrainConfig,
    /// How the trained policy flies.
    pub policy: Pvn2PolicyConfig,
    /// The closed-loop evaluation at the end.
    pub eval: Pvn2EvalConfig,
    /// What follows the supervised stages: nothing (`supervised`, PVN2-BC) or SuReAL
    /// (`sureal`: Stage 1 by supervision and Stage 2 by PPO at once, from the supervised
    /// start).
    pub method: Pvn2Method,
    /// SuReAL's settings (used with `"method": "sureal"`).
    pub sureal: SurealConfig,
    /// What Stage 1 perceives: image features (`none`, plain PVN2) or the instruction's
    /// references grounded through the object database (`few-shot`).
    pub grounding: Pvn2Grounding,
    /// The grounding networks of `"grounding": "few-shot"`.
    pub few_shot: FewShotConfig,
}

/// Where few-shot PVN2's grounding networks come from.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
#[schema(default)]
pub struct FewShotConfig {
    /// A trained grounding model directory (`aviary train grounding --out DIR`, or a
    /// grounding job's `models/`). Without it, the run trains them first with `train`
    /// into its `grounding/` directory.
    #[schema(value_type = Option<String>)]
    pub models: Option<PathBuf>,
    /// The grounding training when `models` is not given (its image size must be the
    /// run's `vision` size).
    pub train: GroundingTrainConfig,
}

/// How a PVN2 run trains after its supervised stages.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Pvn2Method {
    /// Stage 1 by supervision, Stage 2 by behaviour cloning (PVN2-BC).
    #[default]
    Supervised,
    /// Then SuReAL: both learners concurrently, Stage 2 by PPO on intrinsic rewards.
    Sureal,
}

impl Default for Pvn2TrainConfig {
    fn default() -> Self {
        Self {
            seed: 1,
            world: WorldKind::ArenaCage,
            vision: VisionConfig::default(),
            data: OracleDataConfig::default(),
            stage1: Stage1Config::default(),
            stage1_training: Stage1TrainConfig::default(),
            stage2_training: Stage2TrainConfig::default(),
            policy: Pvn2PolicyConfig::default(),
            eval: Pvn2EvalConfig::default(),
            method: Pvn2Method::default(),
            sureal: SurealConfig::default(),
            grounding: Pvn2Grounding::default(),
            few_shot: FewShotConfig::default(),
        }
    }
}

/// Oracle flights recorded for training.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
#[schema(default)]
pub struct OracleDataConfig {
    /// Training flights (generated layouts and 1-2 segment instructions).
    #[schema(minimum = 1)]
    pub episodes: usize,
    /// Held-out flights (other layouts and instructions) for Stage 1's validation loss and
    /// EMD.
    pub held_out: usize,
    /// Flights rendered together and stored as one shard.
    #[schema(minimum = 1)]
    pub batch: usize,
    /// Fly these instructions instead of generated ones: a JSON file in the format
    /// `aviary instructions` writes (its first `episodes` are flown for training, the next
    /// `held_out` held out).
    #[schema(value_type = Option<String>)]
    pub instructions: Option<PathBuf>,
    /// Words seen fewer times in the training instructions map to the unknown word.
    #[schema(minimum = 1)]
    pub min_word_count: usize,
    /// Which objects the generated arenas hold (`catalogue`, `seen`: the catalogue and the
    /// training novel objects, `unseen`: the held-out novel objects only).
    pub landmarks: LandmarkSet,
    /// Which way the drone faces at the start of a generated flight: `along-path` (drif's
    /// template data) or `random`.
    pub start_heading: StartHeading,
}

impl Default for OracleDataConfig {
    fn default() -> Self {
        Self {
            episodes: 2000,
            held_out: 48,
            batch: 32,
            instructions: None,
            min_word_count: 1,
            landmarks: LandmarkSet::Catalogue,
            start_heading: StartHeading::AlongPath,
        }
    }
}

/// Stage 1's training: Adam over whole recorded flights (one flight per step, as drif).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
#[schema(default)]
pub struct Stage1TrainConfig {
    /// Optimizer steps (one flight each).
    pub steps: usize,
    /// Adam learning rate.
    #[schema(exclusive_minimum = 0)]
    pub learning_rate: f64,
    /// Steps between resumable checkpoints.
    #[schema(minimum = 1)]
    pub checkpoint_every: usize,
    /// Steps between held-out losses reported as metrics (0: only at the end).
    pub validate_every: usize,
    /// Also keep the checkpoint of every step that is a multiple of this (0: keep only the
    /// newest two). What a learning curve reads (`bench/pvn2_learning_curve.py`); 0 or a
    /// multiple of `checkpoint_every`, since only those steps are written.
    pub keep_every: usize,
}

impl Default for Stage1TrainConfig {
    fn default() -> Self {
        Self {
            steps: 2000,
            learning_rate: 1e-3,
            checkpoint_every: 200,
            validate_every: 500,
            keep_every: 0,
        }
    }
}

/// Stage 2's behaviour cloning: mini-batches of recorded steps, inputs built from the oracle's
/// visitation labels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
#[schema(default)]
pub struct Stage2TrainConfig {
    /// Optimizer steps.
    pub steps: usize,
    /// Steps per mini-batch.
    #[schema(minimum = 1)]
    pub batch: usize,
    /// Adam learning rate.
    #[schema(exclusive_minimum = 0)]
    pub learning_rate: f64,
    /// Which distributions Stage 2 learns from.
    pub inputs: Stage2Inputs,
    /// Learn only from the oracle flights that stopped at the goal (a failed flight teaches
    /// the wrong stop or a path the oracle could not follow).
    pub successful_only: bool,
    /// DAgger rounds on ground-truth maps after behaviour cloning (drif's corl_2019 Stage 2
    /// DAgger): Stage 2 flies `dagger_flights` training layouts on the oracle's maps, the
    /// oracle labels every state it visits, those join the data, `dagger_steps` more steps.
    pub dagger_rounds: usize,
    /// Flights per DAgger round.
    #[schema(minimum = 1)]
    pub dagger_flights: usize,
    /// Optimizer steps after each DAgger round.
    pub dagger_steps: usize,
    /// The start headings DAgger's flights are split over, evenly (empty: the training
    /// flights' `data.start_heading`), so Stage 2 also learns the states of the tasks it was
    /// not cloned on.
    pub dagger_start_headings: Vec<StartHeading>,
    /// DAgger rounds after those on ground-truth maps in which the whole student flies
    /// (rendered frames, Stage 1's predictions, Stage 2) and the oracle labels every state it
    /// visits; Stage 2 learns those states on Stage 1's predicted maps. Each round flies
    /// `dagger_flights` training layouts over `dagger_start_headings` and takes `dagger_steps`
    /// more steps. drif has no such rounds (its RL stage plays this part); 0 turns them off.
    pub predicted_dagger_rounds: usize,
}

impl Default for Stage2TrainConfig {
    fn default() -> Self {
        Self {
            steps: 1500,
            batch: 256,
            learning_rate: 1e-3,
            inputs: Stage2Inputs::Oracle,
            successful_only: true,
            dagger_rounds: 2,
            dagger_flights: 400,
            dagger_steps: 500,
            dagger_start_headings: vec![StartHeading::AlongPath, StartHeading::Random],
            predicted_dagger_rounds: 0,
        }
    }
}

/// The visitation distributions Stage 2's behaviour cloning sees.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "kebab-case")]
pub enum Stage2Inputs {
    /// The oracle's labels (drif's PVN2-BC).
    Oracle,
    /// Stage 1's predictions on the training flights: Stage 2 learns on the kind of maps it
    /// will fly on.
    Predicted,
}

/// How the trained policy flies.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
#[schema(default)]
pub struct Pvn2PolicyConfig {
    /// Stop when P(stop) exceeds this.
    #[schema(minimum = 0, maximum = 1)]
    pub stop_threshold: f64,
}

impl Default for Pvn2PolicyConfig {
    fn default() -> Self {
        Self {
            stop_threshold: 0.5,
        }
    }
}

/// The closed-loop evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
#[schema(default)]
pub struct Pvn2EvalConfig {
    /// Held-out generated episodes flown by the student (and by the oracle and the baseline).
    pub episodes: usize,
    /// Episodes rendered and flown together.
    #[schema(minimum = 1)]
    pub batch: usize,
    /// Also fly the carrot oracle (the upper bound) and the average baseline.
    pub references: bool,
    /// Which objects the evaluation's arenas hold (as `data.landmarks`).
    pub landmarks: LandmarkSet,
    /// The start heading of the evaluation's task (the report's `eval`, `oracle` and
    /// `baseline`).
    pub start_heading: StartHeading,
    /// Also fly the random-heading task (the harder variant, where the goal often starts out
    /// of view), reported as `random_heading`.
    pub random_heading: bool,
}

impl Default for Pvn2EvalConfig {
    fn default() -> Self {
        Self {
            episodes: 400,
            batch: 25,
            references: true,
            landmarks: LandmarkSet::Catalogue,
            start_heading: StartHeading::AlongPath,
            random_heading: true,
        }
    }
}

fn nested(prefix: &str, e: FieldError) -> FieldError {
    FieldError::new(format!("{prefix}.{}", e.field), e.problem)
}

impl Pvn2TrainConfig {
    /// Checks the configuration, naming the first bad field.
    pub fn validate(&self) -> Result<(), FieldError> {
        if self.world == WorldKind::Orchard {
            return Err(FieldError::new(
                "world",
                "PVN2 flies instructions: arena-cage or arena-large",
            ));
        }
        self.stage1.validate().map_err(|e| nested("stage1", e))?;
        if self.data.episodes == 0 {
            return Err(FieldError::new("data.episodes", "must be at least 1"));
        }
        if self.data.batch == 0 {
            return Err(FieldError::new("data.batch", "must be at least 1"));
        }
        if self.data.min_word_count == 0 {
            return Err(FieldError::new("data.min_word_count", "must be at least 1"));
        }
        let t = &self.stage1_training;
        if !(t.learning_rate.is_finite() && t.learning_rate > 0.0) {
            return Err(FieldError::new(
                "stage1_training.learning_rate",
                "must be positive",
            ));
        }
        if t.checkpoint_every == 0 {
            return Err(FieldError::new(
                "stage1_training.checkpoint_every",
                "must be at least 1",
            ));
        }
        if !t.keep_every.is_multiple_of(t.checkpoint_every) {
            return Err(FieldError::new(
                "stage1_training.keep_every",
                "must be 0 or a multiple of stage1_training.checkpoint_every",
            ));
        }
        let s = &self.stage2_training;
        if !(s.learning_rate.is_finite() && s.learning_rate > 0.0) {
            return Err(FieldError::new(
                "stage2_training.learning_rate",
                "must be positive",
            ));
        }
        if s.batch == 0 {
            return Err(FieldError::new(
                "stage2_training.batch",
                "must be at least 1",
            ));
        }
        if (s.dagger_rounds > 0 || s.predicted_dagger_rounds > 0) && s.dagger_flights == 0 {
            return Err(FieldError::new(
                "stage2_training.dagger_flights",
                "must be at least 1 with dagger_rounds or predicted_dagger_rounds",
            ));
        }
        if !(0.0..=1.0).contains(&self.policy.stop_threshold) {
            return Err(FieldError::new(
                "policy.stop_threshold",
                "must be between 0 and 1",
            ));
        }
        if self.eval.batch == 0 {
            return Err(FieldError::new("eval.batch", "must be at least 1"));
        }
        self.sureal.validate().map_err(|e| nested("sureal", e))?;
        if self.grounding == Pvn2Grounding::FewShot {
            if self.method == Pvn2Method::Sureal {
                return Err(FieldError::new(
                    "method",
                    "sureal is not available with grounding few-shot yet (its rollouts fly plain PVN2)",
                ));
            }
            if self.few_shot.models.is_none() {
                self.few_shot
                    .train
                    .validate()
                    .map_err(|e| nested("few_shot.train", e))?;
                let size = self.few_shot.train.size();
                let v = &self.vision.intrinsics;
                if (size.width, size.height) != (v.width as usize, v.height as usize) {
                    return Err(FieldError::new(
                        "few_shot.train.segmenter.model.width",
                        format!(
                            "the grounding networks' image size must be the vision size, {}x{}",
                            v.width, v.height
                        ),
                    ));
                }
            }
        }
        let v = &self.vision.intrinsics;
        let d = super::feature_net::FeatureNet::DOWNSCALE as u32;
        if !v.width.is_multiple_of(d) || !v.height.is_multiple_of(d) {
            return Err(FieldError::new(
                "vision.intrinsics.width",
                format!("image width and height must be multiples of {d}"),
            ));
        }
        if !(d..=2048).contains(&v.width) || !(d..=2048).contains(&v.height) {
            return Err(FieldError::new(
                "vision.intrinsics.width",
                format!("image width and height must be between {d} and 2048 pixels"),
            ));
        }
        if !(v.hfov_rad > 0.0 && v.hfov_rad < std::f64::consts::PI) {
            return Err(FieldError::new(
                "vision.intrinsics.hfov_rad",
                "must be between 0 and pi",
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn the_default_is_valid_and_errors_name_the_field() {
        Pvn2TrainConfig::default().validate().unwrap();
        let mut c = Pvn2TrainConfig::default();
        c.stage1.lingunet.size = 32;
        assert_eq!(c.validate().unwrap_err().field, "stage1.lingunet.size");
        let c = Pvn2TrainConfig {
            world: WorldKind::Orchard,
            ..Default::default()
        };
        assert_eq!(c.validate().unwrap_err().field, "world");
        let c = Pvn2TrainConfig {
            grounding: Pvn2Grounding::FewShot,
            method: Pvn2Method::Sureal,
            ..Default::default()
        };
        assert_eq!(c.validate().unwrap_err().field, "method");
        let c: Pvn2TrainConfig = serde_json::from_str(r#"{"grounding": "few-shot"}"#).unwrap();
        c.validate().unwrap();
        let c: Pvn2TrainConfig = serde_json::from_str("{}").unwrap();
        assert_eq!(c, Pvn2TrainConfig::default());
    }
}
