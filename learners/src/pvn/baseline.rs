//! drif's instruction-blind AVERAGE baseline (REFERENCE.md A): the training set's mean action
//! sequence, flown open loop whatever the instruction says. Step `k` flies the mean forward
//! speed and yaw rate of the training flights that had a step `k`, and the baseline stops
//! after the training flights' mean number of steps.

use aviary_proto::{Action, VelocityCommand};
use aviary_sim::episode::vision::BatchImagePolicy;
use aviary_sim::episode::{Command, Episode};
use aviary_sim::render::Frame;
use serde::{Deserialize, Serialize};

use super::oracle_data::OracleEpisode;

/// The mean action sequence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AverageBaseline {
    /// Per step: mean forward speed m/s and mean yaw rate rad/s; the baseline stops after the
    /// last.
    pub actions: Vec<[f64; 2]>,
}

impl AverageBaseline {
    /// The mean action sequence of `episodes` (their flying steps; the final stop excluded).
    pub fn fit(episodes: &[OracleEpisode]) -> Self {
        let flying = |e: &OracleEpisode| e.steps.iter().take_while(|s| s.action[2] < 0.5).count();
        let n = episodes.len().max(1) as f64;
        let mean_len = (episodes.iter().map(flying).sum::<usize>() as f64 / n).round() as usize;
        let actions = (0..mean_len)
            .map(|k| {
                let at: Vec<_> = episodes
                    .iter()
                    .filter(|e| flying(e) > k)
                    .map(|e| e.steps[k].action)
                    .collect();
                let m = at.len().max(1) as f64;
                [
                    at.iter().map(|a| f64::from(a[0])).sum::<f64>() / m,
                    at.iter().map(|a| f64::from(a[1])).sum::<f64>() / m,
                ]
            })
            .collect();
        Self { actions }
    }

    /// The command at action step `k`.
    pub fn command(&self, k: usize) -> VelocityCommand {
        match self.actions.get(k) {
            Some([v, w]) => VelocityCommand {
                v_forward: *v,
                yaw_rate: *w,
                stop: false,
            },
            None => VelocityCommand {
                v_forward: 0.0,
                yaw_rate: 0.0,
                stop: true,
            },
        }
    }
}

impl BatchImagePolicy for AverageBaseline {
    fn act_batch(&mut self, _: &[usize], episodes: &[&Episode], _: &[Frame]) -> Vec<Command> {
        episodes
            .iter()
            .map(|e| Command::Action(Action::Velocity(self.command(e.steps() as usize))))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pvn::oracle_data::OracleStep;

    fn episode(actions: &[[f32; 3]]) -> OracleEpisode {
        OracleEpisode {
            seed: 0,
            instruction: String::new(),
            segments: 1,
            path: vec![],
            success: true,
            bounds_min: [0.0, 0.0],
            bounds_max: [1.0, 1.0],
            landmarks: vec![],
            mentioned: vec![],
            steps: actions
                .iter()
                .map(|&action| OracleStep {
                    rgb: vec![],
                    pose: [0.0; 6],
                    action,
                })
                .collect(),
        }
    }

    #[test]
    fn the_mean_sequence_averages_the_flights_that_reach_each_step() {
        let b = AverageBaseline::fit(&[
            episode(&[[0.6, 0.2, 0.0], [0.4, 0.0, 0.0], [0.0, 0.0, 1.0]]),
            episode(&[
                [0.2, -0.2, 0.0],
                [0.2, 0.0, 0.0],
                [0.2, 0.4, 0.0],
                [0.2, 0.2, 0.0],
                [0.0, 0.0, 1.0],
            ]),
        ]);
        // Flying steps 2 and 4: 3 on average.
        assert_eq!(b.actions.len(), 3);
        let close =
            |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).abs() < 1e-6 && (a[1] - b[1]).abs() < 1e-6;
        assert!(close(b.actions[0], [0.4, 0.0]), "{:?}", b.actions);
        assert!(close(b.actions[1], [0.3, 0.0]), "{:?}", b.actions);
        assert!(close(b.actions[2], [0.2, 0.4]), "{:?}", b.actions);
        assert!(b.command(3).stop && !b.command(2).stop);
    }
}
