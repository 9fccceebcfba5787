//! Stage 1's configuration: its sizes, the label and near-field choices, and the weights of
//! its auxiliary losses, as `aviary train pvn2` reads them (`stage1` in a config) and as a
//! checkpoint records them.

use serde::{Deserialize, Serialize};

use aviary_proto::FieldError;

use super::labels::trajectory_label;
use crate::checkpoint::NetworkConfig;
use crate::ground_map::grid::MapGrid;
use crate::lingunet::LingUNetConfig;

/// Channels of the language-gated grounding map (drif: 3).
pub const GROUNDING_CHANNELS: usize = 3;

/// drif's near-field disc, in cells (`Stage1Config::near_field_disc_cells`).
pub(super) fn drif_near_field_disc() -> f64 {
    2.0
}

/// Sizes of Stage 1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
#[schema(default)]
pub struct Stage1Config {
    /// Feature channels per frame (drif: 32).
    #[schema(minimum = 1, maximum = 1024)]
    pub feature_channels: usize,
    /// Cells across the global map (drif: 32 over the 4.7 m arena).
    #[schema(minimum = 1, maximum = 512)]
    pub global_cells: usize,
    /// Cells across the egocentric map, at the global map's scale (drif: 64).
    #[schema(minimum = 8, maximum = 512)]
    pub ego_cells: usize,
    /// The leaky integrator's rate (drif: 0.2).
    #[schema(exclusive_minimum = 0, maximum = 1)]
    pub lambda: f32,
    /// The LingUNet; its input is the features, 3 maps (coverage, inside the world, start)
    /// and, with `grounding_map`, the grounding map's 3 channels.
    pub lingunet: LingUNetConfig,
    /// Word embedding and sentence embedding sizes (drif: 50, 50).
    #[schema(minimum = 1, maximum = 4096)]
    pub embedding: usize,
    /// Where the near-field wedge (what a level camera never images: the ground just ahead
    /// and around the drone) counts as observed: at `every-frame`'s pose (drif's
    /// `cover_init_pos` with the per-step camera poses) or only at the `start`.
    pub near_field: NearField,
    /// Radius of the near field's disc around the drone, in cells of the map (drif: 2, i.e.
    /// 0.29 m in the arena). Inside it the path counts as observed whichever way it goes, so
    /// the labels say which way a path turns off where the drone is (a second segment that
    /// leaves the camera's view at once), not only that it leaves the observed region. The
    /// start marker keeps drif's shape. Checkpoints written before the field existed read
    /// as 2.
    #[serde(default = "drif_near_field_disc")]
    #[schema(minimum = 0, maximum = 64)]
    pub near_field_disc_cells: f64,
    /// Which part of the ground-truth path the trajectory label holds: the `observed` cells
    /// (drif: the rest is the "outside" outcome) or the `whole-path` (Stage 1 also learns
    /// where the path goes through ground it has not seen yet, e.g. which way a second
    /// segment turns). The goal label stays masked either way. Checkpoints written before the
    /// field existed read as `observed`.
    #[serde(default)]
    pub trajectory_label: TrajectoryLabel,
    /// drif's language-gated grounding map (drif: on): 3 channels computed from the map's
    /// features by a 1x1 kernel that the sentence embedding produces, added to LingUNet's
    /// input (then `lingunet.input_channels` = `feature_channels` + 6; without it, + 3).
    pub grounding_map: bool,
    /// Weights of the auxiliary losses ([`AuxWeights`]; drif: 1.0 each, here 0 by default).
    pub aux: AuxWeights,
}

/// Which poses add the near-field wedge to the observed-so-far coverage.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "kebab-case")]
pub enum NearField {
    /// Every frame's pose (drif).
    #[default]
    EveryFrame,
    /// The start pose only (aviary before issue 34).
    Start,
}

/// What the trajectory-visitation label covers ([`Stage1Config::trajectory_label`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "kebab-case")]
pub enum TrajectoryLabel {
    /// The path where the map has been observed; the rest is "outside" (drif).
    #[default]
    Observed,
    /// The whole path on the map, observed or not.
    WholePath,
}

impl TrajectoryLabel {
    /// The trajectory label of `path` (world metres) on `grid`, whose observed-so-far
    /// coverage is `coverage`.
    pub fn label(
        self,
        grid: &MapGrid,
        path: &[aviary_proto::Point2],
        coverage: &[f32],
    ) -> super::labels::VisitationLabel {
        match self {
            TrajectoryLabel::Observed => trajectory_label(grid, path, coverage),
            TrajectoryLabel::WholePath => trajectory_label(grid, path, &vec![1.0; coverage.len()]),
        }
    }
}

impl Default for Stage1Config {
    fn default() -> Self {
        Self {
            feature_channels: 32,
            global_cells: 32,
            ego_cells: 64,
            lambda: 0.2,
            lingunet: LingUNetConfig::default(),
            embedding: 50,
            near_field: NearField::EveryFrame,
            near_field_disc_cells: drif_near_field_disc(),
            trajectory_label: TrajectoryLabel::Observed,
            // drif's auxiliary objectives measured worse at this budget (BENCHMARKS.md, PVN2
            // ablation: 35.0% -> 28.5%): off by default, drif's values one field away.
            grounding_map: false,
            aux: AuxWeights::none(),
        }
    }
}

impl Stage1Config {
    /// Checks that the parts fit together, naming the first bad field.
    pub fn validate(&self) -> Result<(), FieldError> {
        self.lingunet
            .validate()
            .map_err(|e| FieldError::new(format!("lingunet.{}", e.field), e.problem))?;
        if self.lingunet.input_channels != self.lingunet_input_channels() {
            return Err(FieldError::new(
                "lingunet.input_channels",
                if self.grounding_map {
                    "must be feature_channels + 6 (3 maps and the 3 grounding-map channels)"
                } else {
                    "must be feature_channels + 3"
                },
            ));
        }
        self.aux
            .validate(self.grounding_map)
            .map_err(|e| FieldError::new(format!("aux.{}", e.field), e.problem))?;
        if self.lingunet.size != self.ego_cells {
            return Err(FieldError::new("lingunet.size", "must equal ego_cells"));
        }
        if self.lingunet.text != self.embedding {
            return Err(FieldError::new("lingunet.text", "must equal embedding"));
        }
        for (f, v, max) in [
            ("feature_channels", self.feature_channels, 1024),
            ("global_cells", self.global_cells, 512),
            ("ego_cells", self.ego_cells, 512),
            ("embedding", self.embedding, 4096),
        ] {
            if v == 0 || v > max {
                return Err(FieldError::new(f, format!("must be between 1 and {max}")));
            }
        }
        if !(self.lambda > 0.0 && self.lambda <= 1.0) {
            return Err(FieldError::new("lambda", "must be in (0, 1]"));
        }
        if !(0.0..=64.0).contains(&self.near_field_disc_cells) {
            return Err(FieldError::new(
                "near_field_disc_cells",
                "must be between 0 and 64 cells",
            ));
        }
        Ok(())
    }

    /// The trajectory label of `path` (world metres) on the egocentric grid `ego`, whose
    /// observed-so-far coverage is `coverage`, as [`Stage1Config::trajectory_label`] says.
    pub fn trajectory_target(
        &self,
        ego: &MapGrid,
        path: &[aviary_proto::Point2],
        coverage: &[f32],
    ) -> super::labels::VisitationLabel {
        self.trajectory_label.label(ego, path, coverage)
    }

    /// The channels LingUNet reads: the features, 3 maps (coverage, inside, start) and the
    /// grounding map's channels when it is on.
    pub fn lingunet_input_channels(&self) -> usize {
        self.feature_channels
            + 3
            + if self.grounding_map {
                GROUNDING_CHANNELS
            } else {
                0
            }
    }
}

/// Weights of Stage 1's auxiliary losses (drif: 1.0 each; the default: 0, off); each is
/// added to the visitation loss per frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
#[schema(default)]
pub struct AuxWeights {
    /// Mentioned-or-not at each observed landmark's cell, from the grounding map's first
    /// channel (binary cross-entropy; needs `grounding_map`).
    #[schema(minimum = 0)]
    pub grounding: f32,
    /// The landmark's class at each observed landmark's cell, from the map's features
    /// (cross-entropy over every landmark class).
    #[schema(minimum = 0)]
    pub class_map: f32,
    /// Which landmark classes the instruction mentions, from the sentence embedding
    /// (binary cross-entropy per class).
    #[schema(minimum = 0)]
    pub lang: f32,
}

impl Default for AuxWeights {
    fn default() -> Self {
        Self::none()
    }
}

impl AuxWeights {
    /// drif's 2019 configuration: every auxiliary loss at weight 1.0 (needs
    /// `grounding_map`).
    pub fn drif() -> Self {
        Self {
            grounding: 1.0,
            class_map: 1.0,
            lang: 1.0,
        }
    }

    /// No auxiliary loss (PVN2 before issue 34: the visitation loss alone).
    pub fn none() -> Self {
        Self {
            grounding: 0.0,
            class_map: 0.0,
            lang: 0.0,
        }
    }

    /// Checks the weights, naming the first bad one.
    pub fn validate(&self, grounding_map: bool) -> Result<(), FieldError> {
        for (f, w) in [
            ("grounding", self.grounding),
            ("class_map", self.class_map),
            ("lang", self.lang),
        ] {
            if !(w.is_finite() && w >= 0.0) {
                return Err(FieldError::new(f, "must be a number >= 0"));
            }
        }
        if self.grounding > 0.0 && !grounding_map {
            return Err(FieldError::new(
                "grounding",
                "needs grounding_map (the loss trains the grounding map); set it to 0",
            ));
        }
        Ok(())
    }
}

impl NetworkConfig for Stage1Config {
    const ARCHITECTURE: &'static str = "pvn2-stage1";
}
