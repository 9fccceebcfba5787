//! What a vector environment simulates and observes.

use serde::{Deserialize, Serialize};

use aviary_proto::world::{ArenaConfig, OrchardConfig};
use aviary_proto::{FieldError, OrchardScenario, WorldKind, WorldSpec};

use crate::episode::vision::VisionConfig;

use super::reward::RewardConfig;

/// The settings of a [`super::VectorEnv`], parsed from the JSON the Python package sends
/// (every field optional).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VectorEnvConfig {
    /// The camera and scene randomisation (drif's 128x96 at 84 degrees by default).
    pub vision: VisionConfig,
    /// Also observe a per-pixel class mask (0 sky, then [`super::CLASS_NAMES`]).
    pub mask: bool,
    /// Also observe planar depth, metres along the optical axis (0 = sky).
    pub depth: bool,
    /// Orchard scenarios; each episode draws one from its seed. Ignored in arenas.
    pub scenarios: Vec<OrchardScenario>,
    /// Arena parameters (the world's preset when absent).
    pub arena: Option<ArenaConfig>,
    /// Orchard parameters (the defaults when absent).
    pub orchard: Option<OrchardConfig>,
    /// Physics step, seconds.
    pub physics_dt_s: f64,
    /// The reward's terms.
    pub reward: RewardConfig,
}

impl Default for VectorEnvConfig {
    fn default() -> Self {
        Self {
            vision: VisionConfig::default(),
            mask: false,
            depth: false,
            scenarios: vec![OrchardScenario::HeadOn, OrchardScenario::Hidden],
            arena: None,
            orchard: None,
            physics_dt_s: 0.002,
            reward: RewardConfig::default(),
        }
    }
}

impl VectorEnvConfig {
    /// Parses the JSON settings, naming the field of the first problem.
    pub fn from_json(text: &str) -> Result<Self, FieldError> {
        let de = &mut serde_json::Deserializer::from_str(text);
        serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            let field = if path == "." {
                "config".to_string()
            } else {
                path
            };
            FieldError::new(field, e.into_inner().to_string())
        })
    }

    /// Checks the settings for `kind` with `num_envs` sub-environments.
    pub fn validate(&self, kind: WorldKind, num_envs: usize) -> Result<(), FieldError> {
        if num_envs == 0 || num_envs > 4096 {
            return Err(FieldError::new(
                "num_envs",
                format!("must be in 1..=4096, got {num_envs}"),
            ));
        }
        let i = &self.vision.intrinsics;
        if !(8..=1024).contains(&i.width) || !(8..=1024).contains(&i.height) {
            return Err(FieldError::new(
                "vision.intrinsics",
                format!(
                    "width and height must be in 8..=1024 pixels, got {}x{}",
                    i.width, i.height
                ),
            ));
        }
        if !(i.hfov_rad.is_finite() && i.hfov_rad > 0.05 && i.hfov_rad < 3.0) {
            return Err(FieldError::new(
                "vision.intrinsics.hfov_rad",
                format!("must be in (0.05, 3.0) radians, got {}", i.hfov_rad),
            ));
        }
        if kind == WorldKind::Orchard && self.scenarios.is_empty() {
            return Err(FieldError::new(
                "scenarios",
                "needs at least one orchard scenario",
            ));
        }
        if !(self.physics_dt_s.is_finite() && self.physics_dt_s > 0.0 && self.physics_dt_s <= 0.01)
        {
            return Err(FieldError::new(
                "physics_dt_s",
                format!("must be in (0, 0.01] seconds, got {}", self.physics_dt_s),
            ));
        }
        self.reward.validate()
    }

    /// The world of an episode with `seed`: the orchard scenario drawn from the seed.
    pub fn world(&self, kind: WorldKind, seed: u64) -> WorldSpec {
        let mut world = WorldSpec::preset(kind);
        if kind.is_arena() {
            world.arena = self.arena.clone();
        } else {
            world.orchard = self.orchard.clone();
            if !self.scenarios.is_empty() {
                let pick = super::seeds::mix(seed ^ 0x5ce7_a210) % self.scenarios.len() as u64;
                world.scenario = self.scenarios[pick as usize];
            }
        }
        world
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_errors_name_the_problem() {
        let e = VectorEnvConfig::from_json(r#"{"mask": 3}"#).unwrap_err();
        assert_eq!(e.field, "mask");
        let e = VectorEnvConfig::from_json(r#"{"reward": {"success": "big"}}"#).unwrap_err();
        assert_eq!(e.field, "reward.success");
        let e = VectorEnvConfig::from_json(r#"{"colour": true}"#).unwrap_err();
        assert!(e.problem.contains("colour"), "{e}");
        let cfg = VectorEnvConfig::from_json(r#"{"mask": true}"#).unwrap();
        assert!(cfg.mask && !cfg.depth);
    }

    #[test]
    fn validation_names_the_field() {
        let cfg = VectorEnvConfig::default();
        assert_eq!(
            cfg.validate(WorldKind::Orchard, 0).unwrap_err().field,
            "num_envs"
        );
        let mut c = cfg.clone();
        c.scenarios.clear();
        assert_eq!(
            c.validate(WorldKind::Orchard, 1).unwrap_err().field,
            "scenarios"
        );
        assert!(c.validate(WorldKind::ArenaCage, 1).is_ok());
        let mut c = cfg.clone();
        c.vision.intrinsics.width = 4;
        assert_eq!(
            c.validate(WorldKind::ArenaCage, 1).unwrap_err().field,
            "vision.intrinsics"
        );
    }

    #[test]
    fn scenarios_are_drawn_per_seed() {
        let cfg = VectorEnvConfig::default();
        let drawn: std::collections::HashSet<_> = (0..32)
            .map(|s| cfg.world(WorldKind::Orchard, s).scenario)
            .collect();
        assert_eq!(drawn.len(), 2);
        assert_eq!(
            cfg.world(WorldKind::Orchard, 7),
            cfg.world(WorldKind::Orchard, 7)
        );
    }
}
