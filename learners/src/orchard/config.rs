//! The orchard learner's configuration (`aviary train orchard --config FILE.json`): every
//! field has a default, so `{}` is the documented default run (see `examples/orchard.json`).

use aviary_proto::{FieldError, OrchardScenario};
use aviary_sim::episode::vision::VisionConfig;
use aviary_sim::experts::SearchingTeacherParams;
use serde::{Deserialize, Serialize};

use crate::bins::BinRanges;
use crate::resnet8::ResNet8Config;

use crate::segmenter::SegmenterConfig;
use crate::tensors::ImageSize;

/// Everything a training run needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
#[schema(default)]
pub struct OrchardTrainConfig {
    /// Seed of the whole run (episode seeds, shuffling, initial weights).
    pub seed: u64,
    /// Camera and scene randomisation of every episode (rendered at 128x96 by default).
    pub vision: VisionConfig,
    /// Rendered frames are box-downsampled by this factor for the networks (2: 64x48); it
    /// must divide the image size.
    #[schema(minimum = 1)]
    pub downsample: usize,
    /// Teacher demonstrations.
    pub teacher: TeacherDataConfig,
    /// The fruit segmenter.
    pub segmenter: SegmenterConfig,
    /// The waypoint classifier trained by imitation.
    pub student: StudentConfig,
    /// DAgger after imitation.
    pub dagger: DaggerConfig,
    /// The closed-loop policy's failsafes.
    pub policy: ClosedLoopConfig,
    /// The evaluation at the end.
    pub eval: EvalConfig,
}

impl Default for OrchardTrainConfig {
    fn default() -> Self {
        Self {
            seed: 1,
            vision: VisionConfig::default(),
            downsample: 2,
            teacher: TeacherDataConfig::default(),
            segmenter: SegmenterConfig::default(),
            student: StudentConfig::default(),
            dagger: DaggerConfig::default(),
            policy: ClosedLoopConfig::default(),
            eval: EvalConfig::default(),
        }
    }
}

/// Mix of orchard scenarios, as relative weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
#[schema(default)]
pub struct ScenarioMix {
    /// Weight of `head-on` episodes (fruit visible from the start).
    #[schema(minimum = 0)]
    pub head_on: f64,
    /// Weight of `hidden` episodes (fruit occluded or behind the tree at the start).
    #[schema(minimum = 0)]
    pub hidden: f64,
    /// Weight of `no-fruit` episodes (the search behaviour).
    #[schema(minimum = 0)]
    pub no_fruit: f64,
}

impl Default for ScenarioMix {
    fn default() -> Self {
        Self {
            head_on: 0.45,
            hidden: 0.45,
            no_fruit: 0.1,
        }
    }
}

impl ScenarioMix {
    /// The scenario of episode `i` of `n`: deterministic proportions, interleaved.
    pub fn scenario(&self, i: usize) -> OrchardScenario {
        let total = self.head_on + self.hidden + self.no_fruit;
        // A low-discrepancy position in [0, 1) so any prefix of episodes follows the mix.
        let u = ((i as f64 + 0.5) * 0.618_033_988_749_895).fract() * total;
        if u < self.head_on {
            OrchardScenario::HeadOn
        } else if u < self.head_on + self.hidden {
            OrchardScenario::Hidden
        } else {
            OrchardScenario::NoFruit
        }
    }

    fn validate(&self, field: &str) -> Result<(), FieldError> {
        let w = [self.head_on, self.hidden, self.no_fruit];
        if w.iter().any(|v| !v.is_finite() || *v < 0.0) || w.iter().sum::<f64>() <= 0.0 {
            return Err(FieldError::new(
                field,
                "weights must be non-negative and not all zero",
            ));
        }
        Ok(())
    }
}

/// Teacher demonstrations (the thesis: 300 trajectories x 500 steps; here 400 shorter ones,
/// half of them hidden fruit, the scenario that needs the most showing).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
#[schema(default)]
pub struct TeacherDataConfig {
    /// Episodes flown by the teacher.
    #[schema(minimum = 1)]
    pub episodes: usize,
    /// Scenario mix of those episodes.
    pub scenarios: ScenarioMix,
    /// Record every n-th action step (one step is 0.1 s).
    #[schema(minimum = 1)]
    pub record_every: usize,
    /// Episodes rendered per batch.
    #[schema(minimum = 1)]
    pub batch: usize,
    /// The searching teacher.
    pub teacher: SearchingTeacherParams,
}

impl Default for TeacherDataConfig {
    fn default() -> Self {
        Self {
            episodes: 400,
            scenarios: ScenarioMix {
                head_on: 0.4,
                hidden: 0.5,
                no_fruit: 0.1,
            },
            record_every: 1,
            batch: 64,
            // A faster search orbit than the expert's default (0.7 m/s): the teacher still
            // reaches every fruit (60 hidden evaluation episodes: 9.0 -> 7.9 s to the fruit),
            // and its students find hidden fruit before the 20 s limit more often.
            teacher: SearchingTeacherParams {
                search_speed_mps: 0.9,
                ..SearchingTeacherParams::default()
            },
        }
    }
}

/// Imitation of the teacher.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
#[schema(default)]
pub struct StudentConfig {
    /// The ResNet8 (its input size must be the downsampled frame size).
    pub model: ResNet8Config,
    /// Bin ranges of the 1800 logits.
    pub bins: BinRanges,
    /// Optimizer steps of imitation before DAgger.
    pub steps: usize,
    /// Samples per step.
    #[schema(minimum = 1)]
    pub batch: usize,
    /// Adam learning rate at the first imitation step.
    #[schema(exclusive_minimum = 0)]
    pub learning_rate: f64,
    /// Learning rate at the last imitation step: the rate follows a half cosine from
    /// `learning_rate` down to this (equal to `learning_rate`: constant). Annealing lets
    /// fewer steps reach a lower held-out loss than a constant rate.
    #[schema(exclusive_minimum = 0)]
    pub final_learning_rate: f64,
    /// Apply mirror augmentation (to samples where the teacher had seen the fruit: mirroring
    /// the search would teach both orbit directions for the same view).
    pub mirror: bool,
    /// Save a resumable checkpoint every n steps.
    #[schema(minimum = 1)]
    pub checkpoint_every: usize,
    /// Fraction of teacher episodes held out for validation (cross-entropy, IoU, errors).
    #[schema(minimum = 0, exclusive_maximum = 0.9)]
    pub held_out_fraction: f64,
}

impl Default for StudentConfig {
    fn default() -> Self {
        Self {
            model: ResNet8Config {
                height: 48,
                width: 64,
                ..ResNet8Config::default()
            },
            bins: BinRanges::default(),
            steps: 5000,
            batch: 32,
            learning_rate: 1e-3,
            final_learning_rate: 3e-4,
            mirror: true,
            checkpoint_every: 1000,
            held_out_fraction: 0.1,
        }
    }
}

/// DAgger: the learner trains while a worker flies its published students.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
#[schema(default)]
pub struct DaggerConfig {
    /// Learner steps while the rollout worker flies (0 turns DAgger off).
    pub learner_steps: usize,
    /// The learner publishes its weights every n steps.
    #[schema(minimum = 1)]
    pub publish_every: usize,
    /// Episodes per rollout round.
    #[schema(minimum = 1)]
    pub episodes_per_round: usize,
    /// Scenario mix of the rollouts.
    pub scenarios: ScenarioMix,
    /// Initial epsilon, metres (sum over waypoints, REFERENCE.md B).
    #[schema(exclusive_minimum = 0)]
    pub epsilon_start_m: f64,
    /// Final epsilon, metres.
    #[schema(exclusive_minimum = 0)]
    pub epsilon_min_m: f64,
    /// Epsilon is multiplied by this after every round.
    #[schema(exclusive_minimum = 0, maximum = 1)]
    pub epsilon_decay: f64,
    /// Record every n-th visited state.
    #[schema(minimum = 1)]
    pub record_every: usize,
    /// Share of each learner batch drawn from the DAgger aggregate (the rest from the
    /// teacher's demonstrations).
    #[schema(minimum = 0, maximum = 1)]
    pub aggregate_fraction: f64,
    /// Adam learning rate at DAgger's first learner step.
    #[schema(exclusive_minimum = 0)]
    pub learning_rate: f64,
    /// Learning rate at DAgger's last learner step (a half cosine from `learning_rate`;
    /// equal to it: constant).
    #[schema(exclusive_minimum = 0)]
    pub final_learning_rate: f64,
    /// Deterministic interleaving (the default): the worker flies exactly one round per
    /// published version, and the learner takes round k (flown with version k) in before it
    /// publishes version k + 1, so the same seed and config reproduce the run's report byte
    /// for byte, on a busy machine too. The cost: learner and worker meet at every
    /// publication, and whichever is faster waits for the other (`false`: asynchronous
    /// DAgger never waits, but what it learns depends on timing). Local rollouts only: Ray
    /// jobs fly asynchronously, and refuse an explicit `true`.
    pub synchronous: bool,
}

impl Default for DaggerConfig {
    fn default() -> Self {
        Self {
            learner_steps: 3000,
            publish_every: 500,
            episodes_per_round: 48,
            scenarios: ScenarioMix {
                head_on: 0.35,
                hidden: 0.55,
                no_fruit: 0.1,
            },
            epsilon_start_m: 0.2,
            epsilon_min_m: 0.025,
            epsilon_decay: 0.6,
            record_every: 1,
            aggregate_fraction: 0.5,
            learning_rate: 3e-4,
            final_learning_rate: 3e-5,
            synchronous: true,
        }
    }
}

/// What the policy does when the fruit mask is empty.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "kebab-case")]
pub enum EmptyMaskMode {
    /// Never override the network.
    Never,
    /// Always stop translating and yaw (the thesis's rule as written).
    Always,
    /// Only once the fruit has been seen in this episode and then lost (before that, the
    /// network's learned search flies).
    AfterSeen,
}

/// Failsafes of the closed loop (REFERENCE.md B).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
#[schema(default)]
pub struct ClosedLoopConfig {
    /// Hover when the mask covers more than this fraction of the image (the camera is within
    /// about 0.2 m of the fruit, two thirds of the pre-grasp distance).
    #[schema(exclusive_minimum = 0, maximum = 1)]
    pub max_mask_fraction: f64,
    /// A pixel is fruit where the segmenter's probability exceeds this (0.5: its plain
    /// decision; lower finds smaller, farther fruit and more false positives).
    #[schema(exclusive_minimum = 0, exclusive_maximum = 1)]
    pub mask_threshold: f64,
    /// A mask with fewer pixels counts as empty: it neither counts as a sighting nor stops
    /// the empty-mask failsafe (the network still sees it). 3 by default: a fruit 2-2.5 m
    /// away is 1-2 pixels across behind leaves, and a one-frame blip the segmenter drops again
    /// used to start a turn in place that never found it (issue 18's per-episode results).
    pub min_mask_pixels: usize,
    /// When the empty-mask failsafe acts.
    pub empty_mask: EmptyMaskMode,
    /// The empty-mask failsafe waits this many frames with an empty mask before it acts:
    /// meanwhile the network's last waypoints fly again (the segmenter misses a fruit a few
    /// pixels across for a frame or two at 1-2 m, and turning away there loses it). 0 acts
    /// at once (the thesis's rule).
    pub empty_mask_grace_frames: usize,
    /// Yaw of the empty-mask failsafe per action, degrees, towards the side of the image where
    /// the fruit was last seen (left if it never was).
    pub search_yaw_deg: f64,
    /// The empty-mask search also backs away this far along the heading per action, metres
    /// (0: turns in place, the thesis's rule). Fruit lost within about a metre has mostly
    /// left the frame or gone behind leaves near it, where turning alone does not find it.
    #[schema(minimum = 0)]
    pub search_backoff_m: f64,
    /// What the large-mask failsafe does, metres: 0 hovers (the thesis's rule), more backs
    /// away this far along the heading per action (0.5 s), so that the network, which flies
    /// again once the mask is small enough, can retry the approach instead of hovering short
    /// of the pre-grasp pose until time runs out (0.1 by default).
    #[schema(minimum = 0)]
    pub close_backoff_m: f64,
    /// The empty-mask failsafe gives up after yawing this far without the fruit showing
    /// again, degrees: the episode then counts as not having seen the fruit, and the
    /// network's learned search orbit flies until it shows (fruit lost behind leaves does
    /// not come back by turning in place). 0 never gives up.
    #[schema(minimum = 0)]
    pub search_give_up_deg: f64,
    /// Waypoints are decoded as the probability-weighted mean of the bins within this many
    /// bins of the most likely one (0: the thesis's plain argmax).
    pub decode_window: usize,
}

impl Default for ClosedLoopConfig {
    fn default() -> Self {
        Self {
            max_mask_fraction: 0.05,
            mask_threshold: 0.5,
            min_mask_pixels: 3,
            empty_mask: EmptyMaskMode::AfterSeen,
            empty_mask_grace_frames: 0,
            search_yaw_deg: 10.0,
            search_backoff_m: 0.0,
            close_backoff_m: 0.1,
            search_give_up_deg: 0.0,
            decode_window: 0,
        }
    }
}

/// The evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
#[schema(default)]
pub struct EvalConfig {
    /// Head-on episodes.
    pub head_on: usize,
    /// Hidden episodes.
    pub hidden: usize,
    /// Episodes without fruit (angular coverage).
    pub no_fruit: usize,
    /// Head-on runs per 10% occlusion bin, 0-60% (0 skips the table).
    pub per_occlusion_bin: usize,
    /// Episodes rendered per batch.
    #[schema(minimum = 1)]
    pub batch: usize,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self {
            head_on: 100,
            hidden: 100,
            no_fruit: 10,
            per_occlusion_bin: 25,
            batch: 64,
        }
    }
}

impl OrchardTrainConfig {
    /// The rendered image size (the segmenter's input and the stored samples).
    pub fn render_size(&self) -> ImageSize {
        ImageSize {
            width: self.vision.intrinsics.width as usize,
            height: self.vision.intrinsics.height as usize,
        }
    }

    /// The student's input size (the rendered size pooled by `downsample`).
    pub fn student_size(&self) -> ImageSize {
        let f = self.downsample.max(1);
        let r = self.render_size();
        ImageSize {
            width: r.width / f,
            height: r.height / f,
        }
    }

    /// Checks the configuration, naming the first bad field.
    pub fn validate(&self) -> Result<(), FieldError> {
        let f = self.downsample;
        let (w, h) = (self.vision.intrinsics.width, self.vision.intrinsics.height);
        if f == 0 || !(w as usize).is_multiple_of(f) || !(h as usize).is_multiple_of(f) {
            return Err(FieldError::new(
                "downsample",
                "must be positive and divide the image size",
            ));
        }
        let full = self.render_size();
        let size = self.student_size();
        let s = &self.segmenter.model;
        s.validate()
            .map_err(|e| FieldError::new(format!("segmenter.{}", e.field), e.problem))?;
        if (s.width, s.height, s.input_channels) != (full.width, full.height, 3) {
            return Err(FieldError::new(
                "segmenter.model",
                format!(
                    "input must be 3x{}x{} (the rendered frame)",
                    full.height, full.width
                ),
            ));
        }
        let r = &self.student.model;
        r.validate()
            .map_err(|e| FieldError::new(format!("student.{}", e.field), e.problem))?;
        if (r.width, r.height, r.input_channels) != (size.width, size.height, 4) {
            return Err(FieldError::new(
                "student.model",
                format!(
                    "input must be 4x{}x{} (downsampled RGB + mask)",
                    size.height, size.width
                ),
            ));
        }
        if r.logits != crate::bins::LOGITS {
            return Err(FieldError::new("student.model.logits", "must be 1800"));
        }
        self.student
            .bins
            .validate()
            .map_err(|e| FieldError::new(format!("student.{}", e.field), e.problem))?;
        self.teacher.scenarios.validate("teacher.scenarios")?;
        self.dagger.scenarios.validate("dagger.scenarios")?;
        let positive = [
            ("teacher.episodes", self.teacher.episodes),
            ("teacher.record_every", self.teacher.record_every),
            ("teacher.batch", self.teacher.batch),
            ("segmenter.batch", self.segmenter.batch),
            ("student.batch", self.student.batch),
            ("student.checkpoint_every", self.student.checkpoint_every),
            ("dagger.publish_every", self.dagger.publish_every),
            ("dagger.episodes_per_round", self.dagger.episodes_per_round),
            ("dagger.record_every", self.dagger.record_every),
            ("eval.batch", self.eval.batch),
        ];
        for (field, v) in positive {
            if v == 0 {
                return Err(FieldError::new(field, "must be at least 1"));
            }
        }
        let rates = [
            ("segmenter.learning_rate", self.segmenter.learning_rate),
            ("student.learning_rate", self.student.learning_rate),
            (
                "student.final_learning_rate",
                self.student.final_learning_rate,
            ),
            ("dagger.epsilon_start_m", self.dagger.epsilon_start_m),
            ("dagger.epsilon_min_m", self.dagger.epsilon_min_m),
            ("dagger.learning_rate", self.dagger.learning_rate),
            (
                "dagger.final_learning_rate",
                self.dagger.final_learning_rate,
            ),
        ];
        for (field, v) in rates {
            if !(v.is_finite() && v > 0.0) {
                return Err(FieldError::new(field, "must be a positive number"));
            }
        }
        if !(self.dagger.epsilon_decay > 0.0 && self.dagger.epsilon_decay <= 1.0) {
            return Err(FieldError::new("dagger.epsilon_decay", "must be in (0, 1]"));
        }
        if !(0.0..=1.0).contains(&self.dagger.aggregate_fraction) {
            return Err(FieldError::new(
                "dagger.aggregate_fraction",
                "must be in [0, 1]",
            ));
        }
        if !(0.0..0.9).contains(&self.student.held_out_fraction) {
            return Err(FieldError::new(
                "student.held_out_fraction",
                "must be in [0, 0.9)",
            ));
        }
        for (field, v) in [
            ("policy.close_backoff_m", self.policy.close_backoff_m),
            ("policy.search_backoff_m", self.policy.search_backoff_m),
            ("policy.search_give_up_deg", self.policy.search_give_up_deg),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(FieldError::new(field, "must be 0 or more"));
            }
        }
        if !(self.policy.max_mask_fraction > 0.0 && self.policy.max_mask_fraction <= 1.0) {
            return Err(FieldError::new(
                "policy.max_mask_fraction",
                "must be in (0, 1]",
            ));
        }
        if !(self.policy.mask_threshold > 0.0 && self.policy.mask_threshold < 1.0) {
            return Err(FieldError::new(
                "policy.mask_threshold",
                "must be in (0, 1)",
            ));
        }
        if !self.segmenter.dice_weight.is_finite() || self.segmenter.dice_weight < 0.0 {
            return Err(FieldError::new(
                "segmenter.dice_weight",
                "must be a non-negative number",
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_is_valid_and_an_empty_object_parses_to_it() {
        let c: OrchardTrainConfig = serde_json::from_str("{}").unwrap();
        assert_eq!(c, OrchardTrainConfig::default());
        c.validate().unwrap();
        assert_eq!(
            c.student_size(),
            ImageSize {
                width: 64,
                height: 48
            }
        );
    }

    #[test]
    fn the_documented_example_is_the_default() {
        let text = include_str!("../../../examples/orchard.json");
        let c: OrchardTrainConfig = serde_json::from_str(text).unwrap();
        assert_eq!(c, OrchardTrainConfig::default());
    }

    #[test]
    fn bad_fields_are_named() {
        let mut c = OrchardTrainConfig::default();
        c.student.model.width = 128;
        assert_eq!(c.validate().unwrap_err().field, "student.model");
        let mut c = OrchardTrainConfig::default();
        c.dagger.epsilon_decay = 1.5;
        assert_eq!(c.validate().unwrap_err().field, "dagger.epsilon_decay");
        let e = serde_json::from_str::<OrchardTrainConfig>(r#"{"studnet": {}}"#).unwrap_err();
        assert!(e.to_string().contains("studnet"));
    }

    #[test]
    fn the_scenario_mix_follows_its_weights() {
        let m = ScenarioMix::default();
        let n = 1000;
        let head_on = (0..n)
            .filter(|&i| m.scenario(i) == OrchardScenario::HeadOn)
            .count();
        assert!((440..=460).contains(&head_on), "{head_on}");
    }
}
