//! Policies: who chooses the commands.

use aviary_proto::{Action, PolicySpec};

use crate::control::Reference;
use crate::experts::carrot::{CarrotParams, CarrotPlanner};
use crate::experts::ddp::DdpParams;
use crate::experts::labels::waypoints_from_reference;
use crate::experts::orchard_teacher;
use crate::math::DVec2;

use super::core::{Command, Episode};
use super::task::Task;

/// Chooses one command per action period.
pub trait Policy: Send {
    /// The command for the episode's current state.
    fn act(&mut self, episode: &Episode) -> Command;
}

/// Holds position and heading.
#[derive(Debug, Clone, Default)]
pub struct HoverPolicy;

impl Policy for HoverPolicy {
    fn act(&mut self, _episode: &Episode) -> Command {
        Command::Action(Action::Hover)
    }
}

/// The task's privileged expert: the carrot planner on arena tasks, the DDP teacher in the
/// orchard.
#[derive(Debug, Clone, Default)]
pub struct ExpertPolicy {
    /// Carrot parameters at cage scale.
    pub carrot: CarrotParams,
    /// Teacher parameters.
    pub ddp: DdpParams,
    planner: Option<CarrotPlanner>,
    plan: Option<Reference>,
    /// Wall-clock seconds of every DDP solve so far.
    pub solve_times_s: Vec<f64>,
}

/// The teacher replans when the drone is this far from its reference, metres.
const REPLAN_DISTANCE: f64 = 0.3;
/// Waypoint labels: three increments, 0.5 s apart (the thesis's network outputs).
const LABEL_COUNT: usize = 3;
const LABEL_PERIOD: f64 = 0.5;

impl ExpertPolicy {
    /// The expert with default parameters.
    pub fn new() -> Self {
        Self::default()
    }
}

impl Policy for ExpertPolicy {
    fn act(&mut self, ep: &Episode) -> Command {
        let s = *ep.quadrotor().state();
        let pose = ep.pose();
        match ep.task() {
            Task::Arena(a) => {
                let k = a.arena.config.landmark_scale;
                let planner = self.planner.get_or_insert_with(|| {
                    CarrotPlanner::new(self.carrot.scaled(k), a.instruction.path.clone())
                });
                let c = &a.arena.config;
                let v = planner.act(
                    DVec2::new(s.position.x, s.position.y),
                    pose.yaw,
                    c.max_forward_speed,
                    c.max_yaw_rate,
                );
                Command::Action(Action::Velocity(v))
            }
            Task::Orchard(o) => {
                let t = ep.time();
                let stale = match &self.plan {
                    None => true,
                    Some(r) => (r.sample(t).position - s.position).length() > REPLAN_DISTANCE,
                };
                if stale {
                    let radius = ep.quadrotor().params().collision_radius_m;
                    let reference = match orchard_teacher::plan(
                        &o.orchard, &self.ddp, t, s.position, s.velocity, pose.yaw, radius,
                    ) {
                        Some(p) => {
                            self.solve_times_s.push(p.solve_time_s);
                            p.reference
                        }
                        None => orchard_teacher::orbit(&o.orchard, t, s.position, 0.5),
                    };
                    self.plan = Some(reference);
                }
                let reference = self
                    .plan
                    .clone()
                    .unwrap_or_else(|| Reference::hold(s.position, pose.yaw));
                let g = ep.quadrotor().params().gravity;
                let increments =
                    waypoints_from_reference(&reference, t, &pose, LABEL_COUNT, LABEL_PERIOD, g);
                Command::Reference {
                    reference,
                    label: Action::Waypoints {
                        increments,
                        period_s: LABEL_PERIOD,
                    },
                }
            }
        }
    }
}

/// The policy a spec names.
pub fn make_policy(spec: &PolicySpec) -> Box<dyn Policy> {
    match spec {
        PolicySpec::Expert => Box::new(ExpertPolicy::new()),
        PolicySpec::Hover => Box::new(HoverPolicy),
    }
}
