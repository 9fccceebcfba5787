//! SuReAL's intrinsic rewards (`../shared/REFERENCE.md` A2), each its own function, and a
//! per-episode [`RewardTracker`] that adds them up step by step. Nothing here needs the
//! instruction's ground-truth goal: the rewards are computed from Stage 1's predicted
//! visitation distributions, except leaving the ground-truth path, which ends the episode.
//!
//! Maps are the global [`MapGrid`] (world ENU ground plane, metres); distributions are over
//! its cells, row-major, without the outside outcome (each is renormalised over the map).

use aviary_sim::math::DVec2;
use aviary_sim::metrics::transport::grid_emd;
use serde::{Deserialize, Serialize};

use crate::ground_map::grid::MapGrid;
pub use crate::pvn::sureal_config::RewardConfig;

/// One step's reward, by component (their sum is `total`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct RewardBreakdown {
    /// Change of the visitation potential, weighted.
    pub visitation: f64,
    /// Increase of the running maximum of P(goal observed), weighted.
    pub exploration: f64,
    /// The stop reward (non-zero only on the step that stops).
    pub stop: f64,
    /// The step penalty.
    pub step: f64,
    /// The action-range penalty.
    pub action: f64,
    /// The reward for leaving the path (non-zero only on the step that ends the episode so).
    pub off_path: f64,
    /// Sum of the components.
    pub total: f64,
}

/// The visitation potential: minus the earth mover's distance (metres, exact transport on
/// the map grid) between the visited-path map (cells the drone has been in, each with equal
/// mass) and the predicted trajectory distribution. `None` when either has no mass.
pub fn visitation_potential(grid: &MapGrid, visited: &[f32], predicted: &[f32]) -> Option<f64> {
    grid_emd(visited, predicted, grid.cells, grid.cell_m).map(|t| -t.cost)
}

/// The visitation reward of a step: the weighted change of the potential.
pub fn visitation_reward(cfg: &RewardConfig, before: f64, after: f64) -> f64 {
    cfg.visitation_weight * (after - before)
}

/// The exploration reward: how much P(goal observed) rose above its running maximum
/// `best_so_far` (0 when it did not), weighted.
pub fn exploration_reward(cfg: &RewardConfig, best_so_far: f64, p_goal_observed: f64) -> f64 {
    cfg.exploration_weight * (p_goal_observed - best_so_far).max(0.0)
}

/// Earth mover's distance, metres, between a distribution over `grid`'s cells and all its
/// mass at `point`: the expected distance to it (exact: transport to a single point has one
/// plan). `None` when the distribution has no mass.
pub fn emd_to_point(grid: &MapGrid, distribution: &[f32], point: DVec2) -> Option<f64> {
    let mut mass = 0.0;
    let mut moved = 0.0;
    for (k, p) in distribution.iter().take(grid.len()).enumerate() {
        if !(p.is_finite() && *p > 0.0) {
            continue;
        }
        let c = grid.cell_centre(k / grid.cells, k % grid.cells);
        mass += f64::from(*p);
        moved += f64::from(*p) * (c - point).length();
    }
    (mass > 0.0).then(|| moved / mass)
}

/// The stop reward: `-0.5 EMD(predicted goal distribution, stop point) - 3.0 P(goal
/// unobserved)` with the configured weights (the EMD term is dropped when the goal
/// distribution has no mass on the map).
pub fn stop_reward(
    cfg: &RewardConfig,
    grid: &MapGrid,
    goal: &[f32],
    stop_at: DVec2,
    p_goal_unobserved: f64,
) -> f64 {
    let emd = emd_to_point(grid, goal, stop_at).unwrap_or(0.0);
    -cfg.stop_emd_weight * emd - cfg.stop_unobserved_weight * p_goal_unobserved
}

/// The action-range penalty: zero inside `v in [v_min, v_max]`, `|w| <= w_max`; outside,
/// minus the overshoot (summed over both) times the per-unit penalty, capped.
pub fn action_penalty(cfg: &RewardConfig, v: f64, w: f64) -> f64 {
    let over = (v - cfg.v_max).max(0.0) + (cfg.v_min - v).max(0.0) + (w.abs() - cfg.w_max).max(0.0);
    -(cfg.action_penalty_per_unit * over).min(cfg.action_penalty_cap)
}

/// Distance, metres, from `p` to the polyline `path` (its nearest segment); infinite for an
/// empty path.
pub fn distance_to_path(path: &[DVec2], p: DVec2) -> f64 {
    match path {
        [] => f64::INFINITY,
        [only] => (p - *only).length(),
        _ => path
            .windows(2)
            .map(|s| {
                let (a, b) = (s[0], s[1]);
                let ab = b - a;
                let t = if ab.length_squared() > 0.0 {
                    ((p - a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                (p - (a + ab * t)).length()
            })
            .fold(f64::INFINITY, f64::min),
    }
}

/// What the tracker needs about one step, after the action was flown.
#[derive(Debug, Clone, Copy)]
pub struct StepInput<'a> {
    /// Stage 1's predicted trajectory distribution over the map's cells.
    pub trajectory: &'a [f32],
    /// Stage 1's predicted goal distribution over the map's cells.
    pub goal: &'a [f32],
    /// Stage 1's probability that the goal is outside what the drone has observed.
    pub p_goal_unobserved: f64,
    /// The drone's position after the step (ground plane, world), metres.
    pub position: DVec2,
    /// The action's forward speed and yaw rate (normalised units, before clipping).
    pub action: (f64, f64),
    /// Whether the action stopped the episode.
    pub stopped: bool,
    /// Whether the simulator ended the episode after this step (time limit, crash).
    pub ended: bool,
}

/// One episode's reward state: the cells visited, the last visitation potential and the
/// running maximum of P(goal observed).
#[derive(Debug, Clone)]
pub struct RewardTracker {
    cfg: RewardConfig,
    grid: MapGrid,
    path: Vec<DVec2>,
    visited: Vec<f32>,
    potential: Option<f64>,
    best_observed: f64,
}

impl RewardTracker {
    /// A tracker for an episode on `grid` whose ground-truth path is `path` (world, metres),
    /// starting at `start`.
    pub fn new(cfg: RewardConfig, grid: MapGrid, path: Vec<DVec2>, start: DVec2) -> Self {
        let mut visited = vec![0.0f32; grid.len()];
        if let Some((r, c)) = grid.cell_of(start) {
            visited[r * grid.cells + c] = 1.0;
        }
        Self {
            cfg,
            grid,
            path,
            visited,
            potential: None,
            best_observed: 0.0,
        }
    }

    /// The visited-path map so far (1 in every cell the drone has been in).
    pub fn visited(&self) -> &[f32] {
        &self.visited
    }

    /// The reward of one step and whether the episode ends (it stopped, or left the path).
    /// The first step's visitation reward is zero: its potential is the reference.
    pub fn step(&mut self, s: &StepInput<'_>) -> (RewardBreakdown, bool) {
        let cfg = &self.cfg;
        let mut r = RewardBreakdown {
            step: cfg.step_reward,
            action: action_penalty(cfg, s.action.0, s.action.1),
            ..RewardBreakdown::default()
        };
        if let Some((row, col)) = self.grid.cell_of(s.position) {
            self.visited[row * self.grid.cells + col] = 1.0;
        }
        if let Some(after) = visitation_potential(&self.grid, &self.visited, s.trajectory) {
            if let Some(before) = self.potential {
                r.visitation = visitation_reward(cfg, before, after);
            }
            self.potential = Some(after);
        }
        let observed = 1.0 - s.p_goal_unobserved.clamp(0.0, 1.0);
        r.exploration = exploration_reward(cfg, self.best_observed, observed);
        self.best_observed = self.best_observed.max(observed);
        let mut done = false;
        if s.stopped || (s.ended && cfg.stop_at_episode_end) {
            r.stop = stop_reward(cfg, &self.grid, s.goal, s.position, s.p_goal_unobserved);
            done = true;
        } else if distance_to_path(&self.path, s.position) > cfg.off_path_m {
            r.off_path = cfg.off_path_reward;
            done = true;
        }
        r.total = r.visitation + r.exploration + r.stop + r.step + r.action + r.off_path;
        (r, done)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 4 x 4 grid of 1 m cells over [0, 4]^2: cell (r, c) is centred at (c + 0.5, r + 0.5).
    fn grid() -> MapGrid {
        MapGrid::global(DVec2::ZERO, 4.0, 4)
    }

    fn one_hot(k: usize) -> Vec<f32> {
        let mut v = vec![0.0f32; 16];
        v[k] = 1.0;
        v
    }

    #[test]
    fn visitation_potential_is_minus_the_emd() {
        let g = grid();
        // Visited (0, 0); predicted all at (0, 3): 3 m.
        let p = visitation_potential(&g, &one_hot(0), &one_hot(3));
        assert!((p.unwrap_or(f64::NAN) + 3.0).abs() < 1e-12);
        // Visited (0, 0) and (0, 1) equally; predicted half at each of (0, 1) and (0, 3):
        // the shared half at (0, 1) stays and the half at (0, 0) goes to (0, 3), 0.5 x 3 m.
        let mut visited = one_hot(0);
        visited[1] = 1.0;
        let mut pred = one_hot(1);
        pred[3] = 1.0;
        let p = visitation_potential(&g, &visited, &pred).unwrap_or(f64::NAN);
        assert!((p + 1.5).abs() < 1e-12, "{p}");
        assert_eq!(visitation_potential(&g, &one_hot(0), &[0.0; 16]), None);
        // The reward is the weighted change: from -3 to -1.5 at weight 0.3 is +0.45.
        let cfg = RewardConfig::default();
        assert!((visitation_reward(&cfg, -3.0, -1.5) - 0.45).abs() < 1e-12);
    }

    #[test]
    fn exploration_rewards_only_new_maxima() {
        let cfg = RewardConfig::default();
        assert!((exploration_reward(&cfg, 0.2, 0.5) - 0.3).abs() < 1e-12);
        assert_eq!(exploration_reward(&cfg, 0.5, 0.4), 0.0);
        assert_eq!(exploration_reward(&cfg, 0.5, 0.5), 0.0);
    }

    #[test]
    fn stop_reward_hand_computed() {
        let g = grid();
        let cfg = RewardConfig::default();
        // Goal mass split between (0, 0) at (0.5, 0.5) and (3, 3) at (3.5, 3.5); stopping at
        // (0.5, 0.5): EMD = 0.5 x 3 sqrt(2) m. P(unobserved) 0.1.
        let mut goal = one_hot(0);
        goal[15] = 1.0;
        let r = stop_reward(&cfg, &g, &goal, DVec2::new(0.5, 0.5), 0.1);
        let want = -0.5 * (0.5 * 3.0 * 2f64.sqrt()) - 3.0 * 0.1;
        assert!((r - want).abs() < 1e-12, "{r} vs {want}");
        // Stopping on a certain, observed goal costs nothing.
        assert_eq!(
            stop_reward(&cfg, &g, &one_hot(5), DVec2::new(1.5, 1.5), 0.0),
            0.0
        );
        // No goal mass on the map: only the unobserved term.
        assert!((stop_reward(&cfg, &g, &[0.0; 16], DVec2::ZERO, 0.5) + 1.5).abs() < 1e-12);
    }

    #[test]
    fn action_penalty_fires_only_outside_the_range_and_is_capped() {
        let cfg = RewardConfig::default();
        assert_eq!(action_penalty(&cfg, 1.0, -1.5), 0.0);
        assert_eq!(action_penalty(&cfg, -0.5, 2.0), 0.0);
        assert!((action_penalty(&cfg, 2.0, 0.0) + 0.3).abs() < 1e-12);
        assert!((action_penalty(&cfg, -1.0, -2.5) + 1.0).abs() < 1e-12);
        assert_eq!(action_penalty(&cfg, 5.0, 4.0), -2.0);
    }

    #[test]
    fn distance_to_path_uses_the_nearest_segment() {
        let path = [
            DVec2::new(0.0, 0.0),
            DVec2::new(4.0, 0.0),
            DVec2::new(4.0, 4.0),
        ];
        assert!((distance_to_path(&path, DVec2::new(2.0, 1.5)) - 1.5).abs() < 1e-12);
        assert!((distance_to_path(&path, DVec2::new(5.0, 2.0)) - 1.0).abs() < 1e-12);
        assert!((distance_to_path(&path, DVec2::new(-3.0, -4.0)) - 5.0).abs() < 1e-12);
        assert_eq!(distance_to_path(&[], DVec2::ZERO), f64::INFINITY);
    }

    /// Three steps along a straight path towards a predicted trajectory at the far end; then a
    /// step off the path ends the episode; a stop ends another one. Every component is the
    /// hand-computed value and the total is their sum.
    #[test]
    fn the_tracker_adds_up_each_term() {
        let g = grid();
        let cfg = RewardConfig::default();
        let path = vec![DVec2::new(0.5, 0.5), DVec2::new(3.5, 0.5)];
        let mut t = RewardTracker::new(cfg.clone(), g, path.clone(), DVec2::new(0.5, 0.5));
        // The prediction: all trajectory mass on (0, 3).
        let traj = one_hot(3);
        let goal = one_hot(3);
        let step = |t: &mut RewardTracker, x: f64, unobserved: f64, v: f64| {
            t.step(&StepInput {
                trajectory: &traj,
                goal: &goal,
                p_goal_unobserved: unobserved,
                position: DVec2::new(x, 0.5),
                action: (v, 0.0),
                stopped: false,
                ended: false,
            })
        };
        // Step 1 at (0, 0) again: visited {(0,0)}, EMD 3 m, the reference potential.
        let (r, done) = step(&mut t, 0.5, 0.8, 1.0);
        assert!(!done);
        assert_eq!(r.visitation, 0.0);
        assert!((r.exploration - 0.2).abs() < 1e-12);
        assert_eq!((r.step, r.action), (-0.04, 0.0));
        // Step 2 into (0, 1): visited {(0,0), (0,1)} half each -> (0,3): 0.5 x 3 + 0.5 x 2 =
        // 2.5 m; the potential rises by 0.5: +0.15. P(observed) 0.2 again: no exploration.
        let (r, _) = step(&mut t, 1.5, 0.8, 2.0);
        assert!((r.visitation - 0.15).abs() < 1e-12, "{r:?}");
        assert_eq!(r.exploration, 0.0);
        assert!((r.action + 0.3).abs() < 1e-12);
        assert!((r.total - (0.15 + 0.0 - 0.04 - 0.3)).abs() < 1e-12);
        // Step 3 at 2.5 m off the path's end: ends the episode with -1.
        let (r, done) = t.step(&StepInput {
            trajectory: &traj,
            goal: &goal,
            p_goal_unobserved: 0.8,
            position: DVec2::new(3.5, 3.0),
            action: (0.0, 0.0),
            stopped: false,
            ended: false,
        });
        assert!(done);
        assert_eq!(r.off_path, -1.0);
        assert_eq!(r.stop, 0.0);
        // A stop on the predicted goal with P(unobserved) 0.1: -0.3.
        let mut t = RewardTracker::new(cfg, g, path, DVec2::new(0.5, 0.5));
        let (r, done) = t.step(&StepInput {
            trajectory: &traj,
            goal: &goal,
            p_goal_unobserved: 0.1,
            position: DVec2::new(3.5, 0.5),
            action: (0.0, 0.0),
            stopped: true,
            ended: false,
        });
        assert!(done);
        assert!((r.stop + 0.3).abs() < 1e-12, "{r:?}");
        assert_eq!(r.off_path, 0.0);
    }

    /// At the time limit an episode is scored as a stop where it is: 1 m from the predicted
    /// goal with P(unobserved) 0.5 gives -0.5 x 1 - 3 x 0.5 = -2; with the option off, no
    /// stop reward at all.
    #[test]
    fn the_time_limit_scores_as_a_stop_where_the_drone_is() {
        let g = grid();
        let path = vec![DVec2::new(0.5, 0.5), DVec2::new(3.5, 0.5)];
        let goal = one_hot(3);
        let end = StepInput {
            trajectory: &goal,
            goal: &goal,
            p_goal_unobserved: 0.5,
            position: DVec2::new(2.5, 0.5),
            action: (0.0, 0.0),
            stopped: false,
            ended: true,
        };
        let cfg = RewardConfig::default();
        let mut t = RewardTracker::new(cfg.clone(), g, path.clone(), DVec2::new(0.5, 0.5));
        let (r, done) = t.step(&end);
        assert!(done);
        assert!((r.stop + 2.0).abs() < 1e-12, "{r:?}");
        let off = RewardConfig {
            stop_at_episode_end: false,
            ..cfg
        };
        let mut t = RewardTracker::new(off, g, path, DVec2::new(0.5, 0.5));
        let (r, done) = t.step(&end);
        assert!(!done);
        assert_eq!(r.stop, 0.0);
    }
}
