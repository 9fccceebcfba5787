//! Running episodes: one, many in parallel (rayon), or many in lock step for batched policies.

use std::time::{Duration, Instant};

use rayon::prelude::*;

use aviary_proto::{EpisodeRecord, EpisodeSpec};

use crate::error::SimError;

use super::core::{Command, Episode, StepResult};
use super::policy::{Policy, make_policy};

/// Runs one episode to its end with the spec's policy.
pub fn run_episode(spec: &EpisodeSpec) -> Result<EpisodeRecord, SimError> {
    let mut policy = make_policy(&spec.policy);
    run_with_policy(spec, policy.as_mut(), None)
}

/// Runs one episode with `policy`. With `real_time_factor = Some(k)` the loop sleeps so that
/// sim time advances at most `k` times faster than the wall clock; the physics is the same
/// either way (fixed step).
pub fn run_with_policy(
    spec: &EpisodeSpec,
    policy: &mut dyn Policy,
    real_time_factor: Option<f64>,
) -> Result<EpisodeRecord, SimError> {
    let mut ep = Episode::new(spec)?;
    let wall0 = Instant::now();
    loop {
        let cmd = policy.act(&ep);
        let r = ep.step(&cmd)?;
        if let Some(k) = real_time_factor.filter(|k| *k > 0.0) {
            let due = Duration::from_secs_f64(ep.time() / k);
            let elapsed = wall0.elapsed();
            if due > elapsed {
                std::thread::sleep(due - elapsed);
            }
        }
        if r.done.is_some() {
            break;
        }
    }
    Ok(ep.record())
}

/// Runs many episodes in parallel on the current rayon pool, each with its spec's policy.
/// Results keep the order of `specs`.
pub fn run_many(specs: &[EpisodeSpec]) -> Vec<Result<EpisodeRecord, SimError>> {
    specs.par_iter().map(run_episode).collect()
}

/// N episodes stepped in lock step: every call to [`VecEpisodes::step`] advances each running
/// episode by one action period, in parallel. A batched policy (one network forward for all
/// episodes) computes the commands between calls.
pub struct VecEpisodes {
    episodes: Vec<Episode>,
}

impl VecEpisodes {
    /// Builds one episode per spec.
    pub fn new(specs: &[EpisodeSpec]) -> Result<Self, SimError> {
        let episodes = specs
            .par_iter()
            .map(Episode::new)
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self { episodes })
    }

    /// The episodes.
    pub fn episodes(&self) -> &[Episode] {
        &self.episodes
    }

    /// Steps every episode with its command (`commands.len()` must equal the number of
    /// episodes; finished episodes ignore theirs).
    pub fn step(&mut self, commands: &[Command]) -> Result<Vec<StepResult>, SimError> {
        self.episodes
            .par_iter_mut()
            .zip(commands.par_iter())
            .map(|(e, c)| e.step(c))
            .collect()
    }

    /// Whether every episode has ended.
    pub fn all_done(&self) -> bool {
        self.episodes.iter().all(|e| e.outcome().is_some())
    }

    /// Steps until all episodes end, asking `policy` for each command (a shared policy).
    pub fn run(&mut self, policies: &mut [Box<dyn Policy>]) -> Result<(), SimError> {
        while !self.all_done() {
            let commands: Vec<Command> = self
                .episodes
                .iter()
                .zip(policies.iter_mut())
                .map(|(e, p)| p.act(e))
                .collect();
            self.step(&commands)?;
        }
        Ok(())
    }
}
