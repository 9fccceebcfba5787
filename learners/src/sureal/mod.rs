//! SuReAL (supervised and reinforcement learning, asynchronously; `../shared/REFERENCE.md` A
//! and A2): PVN2's Stage 1 learned by supervision while Stage 2 learns by PPO from intrinsic
//! rewards ([`rewards`]) computed from Stage 1's own predictions. [`concurrent`] runs both
//! learners; [`state`] keeps what a stopped run needs to continue.

pub mod concurrent;
pub mod rewards;
pub mod rl_learner;
pub mod rollout;
pub mod state;
