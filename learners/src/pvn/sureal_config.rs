//! The `sureal` section of a PVN2 config: a SuReAL run's settings, its RL learner's and its
//! rewards', as plain data with defaults and validation. They live with the rest of the PVN2
//! config so that the task's config names no method above it; `sureal/` reads them.

use aviary_proto::WorldKind;
use serde::{Deserialize, Serialize};

use crate::rl::ppo::PpoConfig;

/// Settings of a SuReAL run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
#[schema(default)]
pub struct SurealConfig {
    /// The RL learner.
    pub rl: RlLearnerConfig,
    /// PPO iterations the RL learner runs; the run ends when they are done.
    #[schema(minimum = 1)]
    pub rl_iterations: usize,
    /// The supervised learner's Adam learning rate.
    #[schema(exclusive_minimum = 0)]
    pub supervised_learning_rate: f64,
    /// Supervised steps between publications of Stage 1 (drif caps a supervised epoch inside
    /// SuReAL at 300 batches).
    #[schema(minimum = 1)]
    pub supervised_steps_per_epoch: usize,
    /// Threads of the RL learner's pool (rollouts and PPO); 0: share the process's pool.
    #[schema(maximum = 256)]
    pub rl_threads: usize,
    /// Threads of the supervised learner's pool; 0: share the process's pool.
    #[schema(maximum = 256)]
    pub supervised_threads: usize,
    /// Visited-state batches queued before the RL learner waits for the supervised one.
    #[schema(minimum = 1)]
    pub queue: usize,
    /// Every this many RL iterations the greedy policy flies `eval_episodes` held-out
    /// instructions (the learning curve's success); 0: never.
    pub eval_every: usize,
    /// Held-out instructions of each periodic evaluation (the first of the run's evaluation
    /// set).
    pub eval_episodes: usize,
    /// Seed of the supervised learner's sampling and of PPO.
    pub seed: u64,
    /// RL iterations between checkpoints of the RL learner (with a state directory; the
    /// supervised learner checkpoints at every publication).
    #[schema(minimum = 1)]
    pub checkpoint_every: usize,
}

impl Default for SurealConfig {
    fn default() -> Self {
        Self {
            rl: RlLearnerConfig::default(),
            rl_iterations: 400,
            supervised_learning_rate: 1e-3,
            supervised_steps_per_epoch: 300,
            rl_threads: 1,
            supervised_threads: 1,
            queue: 4,
            eval_every: 25,
            eval_episodes: 20,
            seed: 1,
            checkpoint_every: 10,
        }
    }
}

impl SurealConfig {
    /// Checks the settings; errors name the field below `sureal`.
    pub fn validate(&self) -> Result<(), aviary_proto::FieldError> {
        use aviary_proto::FieldError;
        self.rl
            .ppo
            .validate()
            .map_err(|e| FieldError::new(format!("rl.{}", e.field), e.problem))?;
        let at_least_one = [
            ("rl.rollouts", self.rl.rollouts),
            ("rl.iterations_per_epoch", self.rl.iterations_per_epoch),
            ("rl_iterations", self.rl_iterations),
            (
                "supervised_steps_per_epoch",
                self.supervised_steps_per_epoch,
            ),
            ("queue", self.queue),
            ("checkpoint_every", self.checkpoint_every),
        ];
        for (field, v) in at_least_one {
            if v == 0 {
                return Err(FieldError::new(field, "must be at least 1"));
            }
        }
        if !(self.supervised_learning_rate.is_finite() && self.supervised_learning_rate > 0.0) {
            return Err(FieldError::new(
                "supervised_learning_rate",
                "must be positive",
            ));
        }
        if self.rl.world == aviary_proto::WorldKind::Orchard {
            return Err(FieldError::new(
                "rl.world",
                "SuReAL flies instructions: an arena",
            ));
        }
        if !(0.0..=5.0).contains(&self.rl.initial_action_std) {
            return Err(FieldError::new(
                "rl.initial_action_std",
                "must be between 0 and 5 (normalised action units)",
            ));
        }
        if self.rl_threads > 256 || self.supervised_threads > 256 {
            return Err(FieldError::new(
                "rl_threads",
                "at most 256 threads per side",
            ));
        }
        Ok(())
    }
}

/// Settings of the RL learner.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
#[schema(default)]
pub struct RlLearnerConfig {
    /// Rollouts (episodes) per PPO iteration (drif: 20).
    #[schema(minimum = 1)]
    pub rollouts: usize,
    /// PPO iterations per RL epoch (drif: 50); the entropy weight follows the epoch.
    #[schema(minimum = 1)]
    pub iterations_per_epoch: usize,
    /// The arena family the rollouts fly in.
    #[schema(schema_with = crate::schemas::arena_world_schema)]
    pub world: WorldKind,
    /// First episode seed of the rollouts (iteration `i` flies seeds `first_seed + i *
    /// rollouts ..`); keep it clear of the evaluation's seeds.
    pub first_seed: u64,
    /// PPO's settings.
    pub ppo: PpoConfig,
    /// The intrinsic rewards.
    pub rewards: RewardConfig,
    /// Standard deviation of both Normal action heads (normalised units) when SuReAL starts
    /// from a behaviour-cloned Stage 2, whose stds behaviour cloning never fitted; 0 keeps
    /// the network's own.
    #[schema(minimum = 0, maximum = 5)]
    pub initial_action_std: f64,
}

impl Default for RlLearnerConfig {
    fn default() -> Self {
        Self {
            rollouts: 20,
            iterations_per_epoch: 50,
            world: WorldKind::ArenaCage,
            first_seed: 3_000_000,
            ppo: PpoConfig::default(),
            rewards: RewardConfig::default(),
            initial_action_std: 0.2,
        }
    }
}

/// Weights and limits of the rewards (drif's values by default).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
#[schema(default)]
pub struct RewardConfig {
    /// Weight of the visitation potential's change.
    pub visitation_weight: f64,
    /// Weight of the increase of the running maximum of P(goal observed).
    pub exploration_weight: f64,
    /// Weight of the EMD between the predicted goal distribution and the stop point, on stop.
    pub stop_emd_weight: f64,
    /// Weight of P(goal unobserved), on stop.
    pub stop_unobserved_weight: f64,
    /// Reward of every step (a penalty: negative).
    pub step_reward: f64,
    /// Lowest forward-speed action without penalty (normalised units).
    pub v_min: f64,
    /// Highest forward-speed action without penalty (normalised units).
    pub v_max: f64,
    /// Largest yaw-rate action magnitude without penalty (normalised units).
    pub w_max: f64,
    /// Penalty per unit of overshoot beyond those limits.
    pub action_penalty_per_unit: f64,
    /// Cap of the action-range penalty.
    pub action_penalty_cap: f64,
    /// Distance from the ground-truth path beyond which the episode ends, metres.
    pub off_path_m: f64,
    /// Reward of ending the episode off the path.
    pub off_path_reward: f64,
    /// Score an episode the simulator ended (time limit, crash) as a stop where it ended.
    /// Without it never stopping dodges the stop reward, which is never positive, and PPO
    /// learns exactly that (measured: P(stop) fell from 0.6 to 0.05 over 150 iterations of
    /// drif's sizes, BENCHMARKS.md's SuReAL section). An aviary addition to A2's rewards.
    pub stop_at_episode_end: bool,
}

impl Default for RewardConfig {
    fn default() -> Self {
        Self {
            visitation_weight: 0.3,
            exploration_weight: 1.0,
            stop_emd_weight: 0.5,
            stop_unobserved_weight: 3.0,
            step_reward: -0.04,
            v_min: -0.5,
            v_max: 1.7,
            w_max: 2.0,
            action_penalty_per_unit: 1.0,
            action_penalty_cap: 2.0,
            off_path_m: 2.0,
            off_path_reward: -1.0,
            stop_at_episode_end: true,
        }
    }
}
