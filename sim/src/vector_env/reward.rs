//! The environments' reward: dense progress towards the goal, a bonus on success and a
//! penalty on a crash. The task metrics (success, EMD, ...) come in the episode summary
//! whatever the reward, so a researcher may train on any reward of their own.

use serde::{Deserialize, Serialize};

use aviary_proto::{FieldError, Outcome};

use crate::episode::{Episode, Task};

/// The reward's terms.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardConfig {
    /// Reward per metre the goal distance shrank over the step (grows negative moving away).
    /// The goal distance is on the ground plane in arenas (to the instruction's goal) and in
    /// 3-D in the orchard (to the pre-grasp pose); a tree without fruit has none.
    pub progress_per_m: f64,
    /// Added on the step that ends in success.
    pub success: f64,
    /// Added on the step that ends in a crash (negative: a penalty).
    pub crash: f64,
    /// Added on every step (negative: a time penalty).
    pub per_step: f64,
}

impl Default for RewardConfig {
    fn default() -> Self {
        Self {
            progress_per_m: 1.0,
            success: 10.0,
            crash: -5.0,
            per_step: -0.01,
        }
    }
}

impl RewardConfig {
    /// Checks that every term is finite.
    pub fn validate(&self) -> Result<(), FieldError> {
        for (name, v) in [
            ("reward.progress_per_m", self.progress_per_m),
            ("reward.success", self.success),
            ("reward.crash", self.crash),
            ("reward.per_step", self.per_step),
        ] {
            if !v.is_finite() {
                return Err(FieldError::new(name, "must be a finite number"));
            }
        }
        Ok(())
    }

    /// The reward of one step whose goal distance went from `before` to `after` (metres)
    /// and which ended with `outcome` (`None` while flying).
    pub fn step_reward(
        &self,
        before: Option<f64>,
        after: Option<f64>,
        outcome: Option<Outcome>,
    ) -> f64 {
        let progress = match (before, after) {
            (Some(b), Some(a)) => self.progress_per_m * (b - a),
            _ => 0.0,
        };
        let terminal = match outcome {
            Some(Outcome::Success) => self.success,
            Some(Outcome::Crash) => self.crash,
            _ => 0.0,
        };
        progress + terminal + self.per_step
    }
}

/// The episode's goal distance, metres (see [`RewardConfig::progress_per_m`]).
pub fn goal_distance(episode: &Episode) -> Option<f64> {
    let p = episode.quadrotor().state().position;
    match episode.task() {
        Task::Arena(a) => Some((p.truncate() - a.instruction.goal()).length()),
        Task::Orchard(o) => o.orchard.pre_grasp.map(|g| (p - g.position).length()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_rewards() {
        let r = RewardConfig::default();
        // Closing 0.3 m while flying: 0.3 - 0.01.
        assert!((r.step_reward(Some(2.0), Some(1.7), None) - 0.29).abs() < 1e-12);
        // Moving away 0.1 m and crashing: -0.1 - 5 - 0.01.
        assert!((r.step_reward(Some(1.0), Some(1.1), Some(Outcome::Crash)) + 5.11).abs() < 1e-12);
        // Success bonus; no goal (a tree without fruit) gives no progress term.
        assert!((r.step_reward(None, None, Some(Outcome::Success)) - 9.99).abs() < 1e-12);
        assert!((r.step_reward(None, None, Some(Outcome::Timeout)) + 0.01).abs() < 1e-12);
        let mut bad = r.clone();
        bad.crash = f64::NAN;
        assert_eq!(bad.validate().unwrap_err().field, "reward.crash");
    }
}
