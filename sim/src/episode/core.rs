//! The episode state machine.

use aviary_proto::episode::TimedAction;
use aviary_proto::{
    Action, EpisodeRecord, EpisodeSpec, EpisodeSummary, FieldError, Outcome, Pose, PoseIncrement,
    TrajectorySample, VelocityCommand, WorldKind,
};

use crate::collision::CrashDetector;
use crate::control::{
    AttitudeGains, FlightController, PositionTracker, Reference, ReferenceSample, TrackerGains,
    VelocityController, VelocityGains,
};
use crate::error::SimError;
use crate::math::{DVec2, DVec3, heading_of, pose_of, rotate2, wrap_angle};
use crate::metrics::navigation::RESAMPLE_FRACTION;
use crate::metrics::path_emd;
use crate::path;
use crate::quadrotor::{Quadrotor, QuadrotorParams};

use super::task::Task;

/// A new reference continues the running one when the drone is within this of it, metres.
const CHAIN_TOLERANCE_M: f64 = 0.5;

/// What a policy sends for one action period.
#[derive(Debug, Clone)]
pub enum Command {
    /// A policy action (logged as given).
    Action(Action),
    /// A reference trajectory to track over the period (experts), logged as `label`.
    Reference {
        /// The trajectory, in episode sim time.
        reference: Reference,
        /// How the step is logged (the waypoints the expert will fly through).
        label: Action,
    },
}

/// State-only observation (images come with the renderer).
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// Sim time, seconds.
    pub t: f64,
    /// Pose, world frame.
    pub pose: Pose,
    /// Velocity, world frame, m/s.
    pub velocity: [f64; 3],
    /// Body angular rate, rad/s.
    pub angular_velocity: [f64; 3],
    /// The instruction text (arenas).
    pub instruction: Option<String>,
}

/// The result of one step.
#[derive(Debug, Clone, PartialEq)]
pub struct StepResult {
    /// The observation after the step.
    pub observation: Observation,
    /// Set when the episode has ended.
    pub done: Option<Outcome>,
}

#[derive(Debug, Clone)]
enum Mode {
    Velocity(VelocityController, VelocityCommand),
    Track(Reference),
}

/// One episode in flight.
#[derive(Debug, Clone)]
pub struct Episode {
    spec: EpisodeSpec,
    task: Task,
    quad: Quadrotor,
    flight: FlightController,
    tracker: PositionTracker,
    mode: Mode,
    crash: CrashDetector,
    dt: f64,
    substeps: u64,
    record_every: u64,
    t: f64,
    steps: u32,
    physics_steps: u64,
    outcome: Option<Outcome>,
    trajectory: Vec<TrajectorySample>,
    actions: Vec<TimedAction>,
    path_length: f64,
    azimuth: Azimuth,
    collided_with: Option<u32>,
}

/// Unwrapped azimuth of the drone around the target tree, for angular coverage.
#[derive(Debug, Clone, Copy, Default)]
struct Azimuth {
    last: f64,
    unwrapped: f64,
    min: f64,
    max: f64,
}

impl Azimuth {
    fn start(a: f64) -> Self {
        Self {
            last: a,
            unwrapped: 0.0,
            min: 0.0,
            max: 0.0,
        }
    }

    fn update(&mut self, a: f64) {
        self.unwrapped += wrap_angle(a - self.last);
        self.last = a;
        self.min = self.min.min(self.unwrapped);
        self.max = self.max.max(self.unwrapped);
    }

    fn coverage(&self) -> f64 {
        (self.max - self.min).min(std::f64::consts::TAU)
    }
}

fn validate_spec(spec: &EpisodeSpec) -> Result<(), FieldError> {
    if !(spec.physics_dt_s.is_finite() && spec.physics_dt_s > 0.0 && spec.physics_dt_s <= 0.01) {
        return Err(FieldError::new(
            "physics_dt_s",
            format!("must be in (0, 0.01] seconds, got {}", spec.physics_dt_s),
        ));
    }
    if !(spec.record_period_s.is_finite() && spec.record_period_s >= spec.physics_dt_s) {
        return Err(FieldError::new(
            "record_period_s",
            "must be at least physics_dt_s",
        ));
    }
    Ok(())
}

fn check_finite(field: &str, values: &[f64]) -> Result<(), FieldError> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(FieldError::new(field, "must be finite numbers"))
    }
}

fn validate_action(a: &Action) -> Result<(), FieldError> {
    match a {
        Action::Velocity(v) => check_finite("action.velocity", &[v.v_forward, v.yaw_rate]),
        Action::PoseIncrement(p) => check_finite("action.pose_increment", &p.to_array()),
        Action::Waypoints {
            increments,
            period_s,
        } => {
            if increments.is_empty() {
                return Err(FieldError::new(
                    "action.increments",
                    "needs at least one waypoint",
                ));
            }
            if !(period_s.is_finite() && *period_s > 0.0) {
                return Err(FieldError::new("action.period_s", "must be positive"));
            }
            for (i, p) in increments.iter().enumerate() {
                check_finite(&format!("action.increments[{i}]"), &p.to_array())?;
            }
            Ok(())
        }
        Action::Hover => Ok(()),
    }
}

impl Episode {
    /// Builds the episode for `spec` (the reset for its seed).
    pub fn new(spec: &EpisodeSpec) -> Result<Self, SimError> {
        validate_spec(spec)?;
        let task = Task::from_spec(spec)?;
        Self::with_task(spec, task, QuadrotorParams::default())
    }

    /// An episode for an explicit task and vehicle.
    pub fn with_task(
        spec: &EpisodeSpec,
        task: Task,
        params: QuadrotorParams,
    ) -> Result<Self, SimError> {
        validate_spec(spec)?;
        params.validate()?;
        let (start, yaw) = task.start();
        let quad = Quadrotor::hovering(params.clone(), start, yaw);
        let flight = FlightController::new(&params, &AttitudeGains::default());
        let dt = spec.physics_dt_s;
        let substeps = (task.action_period() / dt).round().max(1.0) as u64;
        let record_every = (spec.record_period_s / dt).round().max(1.0) as u64;
        let mode = Mode::Track(Reference::hold(start, yaw));
        let crash = CrashDetector::new(params.collision_radius_m, start);
        let azimuth = match &task {
            Task::Orchard(o) => {
                let c = o.orchard.target().base;
                Azimuth::start((start.y - c.y).atan2(start.x - c.x))
            }
            Task::Arena(_) => Azimuth::default(),
        };
        let mut ep = Self {
            spec: spec.clone(),
            task,
            quad,
            flight,
            tracker: PositionTracker::new(TrackerGains::default()),
            mode,
            crash,
            dt,
            substeps,
            record_every,
            t: 0.0,
            steps: 0,
            physics_steps: 0,
            outcome: None,
            trajectory: Vec::new(),
            actions: Vec::new(),
            path_length: 0.0,
            azimuth,
            collided_with: None,
        };
        ep.record_sample();
        Ok(ep)
    }

    /// Resets to the episode of `seed` (same world family and settings).
    pub fn reset(&mut self, seed: u64) -> Result<(), SimError> {
        let mut spec = self.spec.clone();
        spec.seed = seed;
        *self = Self::with_task(&spec, Task::from_spec(&spec)?, self.quad.params().clone())?;
        Ok(())
    }

    /// The spec.
    pub fn spec(&self) -> &EpisodeSpec {
        &self.spec
    }

    /// The task (privileged: experts read it, students must not).
    pub fn task(&self) -> &Task {
        &self.task
    }

    /// The vehicle.
    pub fn quadrotor(&self) -> &Quadrotor {
        &self.quad
    }

    /// Sim time, seconds.
    pub fn time(&self) -> f64 {
        self.t
    }

    /// Actions taken.
    pub fn steps(&self) -> u32 {
        self.steps
    }

    /// Physics steps integrated.
    pub fn physics_steps(&self) -> u64 {
        self.physics_steps
    }

    /// Clearance queries the crash detector has made.
    pub fn clearance_queries(&self) -> u64 {
        self.crash.queries()
    }

    /// Sim time of one action period, seconds.
    pub fn action_period(&self) -> f64 {
        self.substeps as f64 * self.dt
    }

    /// How the episode ended, once it has.
    pub fn outcome(&self) -> Option<Outcome> {
        self.outcome
    }

    /// The current pose.
    pub fn pose(&self) -> Pose {
        let s = self.quad.state();
        pose_of(s.position, s.attitude)
    }

    /// The observation a policy may use.
    pub fn observation(&self) -> Observation {
        let s = self.quad.state();
        Observation {
            t: self.t,
            pose: self.pose(),
            velocity: s.velocity.to_array(),
            angular_velocity: s.angular_velocity.to_array(),
            instruction: match &self.task {
                Task::Arena(a) => Some(a.instruction.text.clone()),
                Task::Orchard(_) => None,
            },
        }
    }

    /// The current reference sample of the drone's own state (start of a new reference).
    /// Where a new reference starts: the running reference's state now when the drone is
    /// tracking it closely (so chained references neither jump nor let tracking errors, such
    /// as a slow sag, accumulate), otherwise the measured state.
    fn current_sample(&self) -> ReferenceSample {
        let s = self.quad.state();
        if let Mode::Track(r) = &self.mode {
            let want = r.sample(self.t);
            if (want.position - s.position).length() < CHAIN_TOLERANCE_M {
                return want;
            }
        }
        ReferenceSample {
            position: s.position,
            velocity: s.velocity,
            acceleration: DVec3::ZERO,
            yaw: heading_of(s.attitude),
            yaw_rate: 0.0,
        }
    }

    fn increment_target(&self, inc: &PoseIncrement, yaw0: f64, origin: DVec3) -> (DVec3, f64) {
        let d = rotate2(DVec2::new(inc.dx, inc.dy), yaw0);
        (origin + DVec3::new(d.x, d.y, inc.dz), yaw0 + inc.dyaw)
    }

    fn flight_height(&self) -> f64 {
        match &self.task {
            Task::Arena(a) => a.arena.config.flight_height_m,
            Task::Orchard(_) => self.quad.state().position.z,
        }
    }

    /// Flies one action period. Returns an error (and changes nothing) for a malformed action.
    pub fn step(&mut self, command: &Command) -> Result<StepResult, SimError> {
        if let Some(done) = self.outcome {
            return Ok(StepResult {
                observation: self.observation(),
                done: Some(done),
            });
        }
        let label = match command {
            Command::Action(a) => a.clone(),
            Command::Reference { label, .. } => label.clone(),
        };
        if let Command::Action(a) = command {
            validate_action(a)?;
        }
        self.actions.push(TimedAction {
            t: self.t,
            action: label,
        });
        self.steps += 1;
        match command {
            Command::Action(Action::Velocity(v)) => {
                let v = self.limit_velocity(v);
                if v.stop {
                    self.finish_stop();
                    return Ok(StepResult {
                        observation: self.observation(),
                        done: self.outcome,
                    });
                }
                match &mut self.mode {
                    Mode::Velocity(_, cmd) => *cmd = v,
                    _ => {
                        let vc = VelocityController::new(
                            VelocityGains::default(),
                            self.flight_height(),
                            &self.quad,
                        );
                        self.mode = Mode::Velocity(vc, v);
                    }
                }
            }
            Command::Action(Action::PoseIncrement(inc)) => {
                // Reach the increment at the end of the period still moving at the increment's
                // mean velocity, so a stream of increments flies smoothly instead of stopping
                // at every frame.
                let start = self.current_sample();
                let (target, yaw) = self.increment_target(inc, start.yaw, start.position);
                let end = self.t + self.action_period();
                self.mode = Mode::Track(Reference::through_waypoints(
                    self.t,
                    start,
                    &[(end, target, yaw)],
                ));
            }
            Command::Action(Action::Waypoints {
                increments,
                period_s,
            }) => {
                let start = self.current_sample();
                let wps: Vec<(f64, DVec3, f64)> = increments
                    .iter()
                    .enumerate()
                    .map(|(i, inc)| {
                        let (p, y) = self.increment_target(inc, start.yaw, start.position);
                        (self.t + period_s * (i + 1) as f64, p, y)
                    })
                    .collect();
                self.mode = Mode::Track(Reference::through_waypoints(self.t, start, &wps));
            }
            Command::Action(Action::Hover) => {
                let s = self.current_sample();
                self.mode = Mode::Track(Reference::hold(s.position, s.yaw));
            }
            Command::Reference { reference, .. } => self.mode = Mode::Track(reference.clone()),
        }
        for _ in 0..self.substeps {
            self.physics_step();
            if self.outcome.is_some() {
                break;
            }
        }
        if self.outcome.is_none() {
            self.check_limits();
        }
        if self.outcome.is_some() {
            self.record_sample();
        }
        Ok(StepResult {
            observation: self.observation(),
            done: self.outcome,
        })
    }

    fn limit_velocity(&self, v: &VelocityCommand) -> VelocityCommand {
        match &self.task {
            Task::Arena(a) => VelocityCommand {
                v_forward: v.v_forward.clamp(0.0, a.arena.config.max_forward_speed),
                yaw_rate: v
                    .yaw_rate
                    .clamp(-a.arena.config.max_yaw_rate, a.arena.config.max_yaw_rate),
                stop: v.stop,
            },
            Task::Orchard(_) => VelocityCommand {
                v_forward: v.v_forward.clamp(-1.0, 1.0),
                yaw_rate: v.yaw_rate.clamp(-1.0, 1.0),
                stop: v.stop,
            },
        }
    }

    fn physics_step(&mut self) {
        let accel = match &mut self.mode {
            Mode::Velocity(vc, cmd) => vc.command(&self.quad, cmd, self.dt),
            Mode::Track(r) => self.tracker.command(&self.quad, &r.sample(self.t)),
        };
        let rotors = self.flight.rotor_commands(&self.quad, &accel);
        let before = self.quad.state().position;
        self.quad.step(&rotors, self.dt);
        self.physics_steps += 1;
        self.t = self.physics_steps as f64 * self.dt;
        let s = *self.quad.state();
        self.path_length += (s.position - before).length();
        if let Some(id) = self.crash.check(self.task.world(), s.position) {
            self.outcome = Some(Outcome::Crash);
            self.collided_with = Some(id);
            return;
        }
        if let Task::Orchard(o) = &self.task
            && let Some(pg) = o.orchard.pre_grasp
        {
            let c = &o.orchard.config;
            if (s.position - pg.position).length() < c.success_position_m
                && wrap_angle(heading_of(s.attitude) - pg.yaw).abs() < c.success_yaw_rad
                && s.velocity.length() < c.success_speed_mps
            {
                self.outcome = Some(Outcome::Success);
                return;
            }
        }
        if self.physics_steps.is_multiple_of(self.record_every) {
            self.record_sample();
            self.check_path();
        }
    }

    fn check_path(&mut self) {
        let p = self.quad.state().position;
        match &self.task {
            Task::Arena(a) if !a.instruction.has_ground_truth() => {}
            Task::Arena(a) => {
                let d = path::project(
                    &a.instruction.path,
                    &a.cum,
                    p.truncate(),
                    0,
                    a.instruction.path.len(),
                )
                .1;
                if d > a.arena.config.left_path_m {
                    self.outcome = Some(Outcome::LeftPath);
                }
            }
            Task::Orchard(o) => {
                let c = o.orchard.target().base;
                self.azimuth.update((p.y - c.y).atan2(p.x - c.x));
                if (p.truncate() - c).length() > o.orchard.config.work_radius_m {
                    self.outcome = Some(Outcome::LeftPath);
                }
            }
        }
    }

    fn check_limits(&mut self) {
        match &self.task {
            Task::Arena(a) => {
                if self.steps >= a.arena.config.horizon_actions {
                    self.outcome = Some(Outcome::Timeout);
                }
            }
            Task::Orchard(o) => {
                if self.t >= o.orchard.config.time_limit_s - 1e-9 {
                    self.outcome = Some(Outcome::Timeout);
                }
            }
        }
    }

    fn finish_stop(&mut self) {
        let p = self.quad.state().position.truncate();
        self.outcome = Some(match &self.task {
            Task::Arena(a) => {
                if a.instruction.has_ground_truth()
                    && (p - a.instruction.goal()).length() <= a.arena.config.success_radius_m()
                {
                    Outcome::Success
                } else {
                    Outcome::Missed
                }
            }
            Task::Orchard(_) => Outcome::Missed,
        });
        self.record_sample();
    }

    fn record_sample(&mut self) {
        let s = self.quad.state();
        let sample = TrajectorySample {
            t: self.t,
            pose: pose_of(s.position, s.attitude),
            velocity: s.velocity.to_array(),
            angular_velocity: s.angular_velocity.to_array(),
        };
        if self.trajectory.last().is_some_and(|l| l.t == sample.t) {
            return;
        }
        self.trajectory.push(sample);
    }

    /// The flown path on the ground plane (recorded samples).
    pub fn flown_path(&self) -> Vec<DVec2> {
        self.trajectory
            .iter()
            .map(|s| DVec2::new(s.pose.position[0], s.pose.position[1]))
            .collect()
    }

    /// The episode's summary so far.
    pub fn summary(&self) -> EpisodeSummary {
        let outcome = self.outcome.unwrap_or(Outcome::Timeout);
        let final_pose = self.pose();
        let p = DVec3::from_array(final_pose.position);
        let mut summary = EpisodeSummary {
            outcome,
            success: outcome == Outcome::Success,
            steps: self.steps,
            physics_steps: self.physics_steps,
            sim_time_s: self.t,
            world: self.spec.world.kind.as_str().to_string(),
            seed: self.spec.seed,
            scenario: None,
            final_pose,
            goal: None,
            goal_distance_m: None,
            path_length_m: self.path_length,
            instruction: None,
            goal_visible: None,
            emd_m: None,
            occlusion: None,
            angular_coverage_rad: None,
            collided_with: self
                .collided_with
                .and_then(|id| self.task.world().object(id))
                .map(|o| o.name.clone()),
        };
        match &self.task {
            Task::Arena(a) => {
                let goal = a.instruction.goal();
                let h = a.arena.config.flight_height_m;
                summary.goal = Some(Pose::level([goal.x, goal.y, h], final_pose.yaw));
                summary.goal_distance_m = Some((p.truncate() - goal).length());
                summary.instruction = Some(a.instruction.text.clone());
                summary.goal_visible = Some(a.instruction.goal_visible_from_start());
                let step = RESAMPLE_FRACTION * a.arena.config.size_m;
                summary.emd_m = Some(path_emd(&self.flown_path(), &a.instruction.path, step));
            }
            Task::Orchard(o) => {
                summary.scenario = Some(o.orchard.scenario.as_str().to_string());
                if let Some(pg) = o.orchard.pre_grasp {
                    summary.goal = Some(Pose::level(pg.position.to_array(), pg.yaw));
                    summary.goal_distance_m = Some((p - pg.position).length());
                }
                summary.occlusion = o.orchard.occlusion.map(|occ| occ.fraction);
                summary.angular_coverage_rad = Some(self.azimuth.coverage());
            }
        }
        summary
    }

    /// The whole episode as written by `aviary episode --out`.
    pub fn record(&self) -> EpisodeRecord {
        EpisodeRecord {
            spec: self.spec.clone(),
            summary: self.summary(),
            objects: self.task.world().object_infos(),
            ground_truth_path: match &self.task {
                Task::Arena(a) => Some(a.instruction.path.iter().map(|p| p.to_array()).collect()),
                Task::Orchard(_) => None,
            },
            trajectory: self.trajectory.clone(),
            actions: self.actions.clone(),
        }
    }

    /// World family of the episode.
    pub fn world_kind(&self) -> WorldKind {
        self.spec.world.kind
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::instructions::Instruction;
    use aviary_proto::{PolicySpec, WorldSpec};

    fn velocity(v_forward: f64, stop: bool) -> Command {
        Command::Action(Action::Velocity(VelocityCommand {
            v_forward,
            yaw_rate: 0.0,
            stop,
        }))
    }

    #[test]
    fn a_free_instruction_has_no_path_to_leave_and_no_goal_to_reach() {
        let spec = EpisodeSpec::new(
            WorldSpec::preset(WorldKind::ArenaCage),
            3,
            PolicySpec::Expert,
        );
        let generated = Episode::new(&spec).unwrap();
        let Task::Arena(a) = generated.task() else {
            panic!("an arena task");
        };
        // Started at the generated goal, a stop there is a success only with the path.
        let goal = a.instruction.goal();
        let free = Instruction::free("stop here", goal, a.instruction.start_yaw);
        assert!(!free.has_ground_truth() && a.instruction.has_ground_truth());
        let mut judged = a.instruction.clone();
        judged.path = vec![goal, goal + DVec2::new(0.01, 0.0)];
        for (instruction, want) in [(judged, Outcome::Success), (free.clone(), Outcome::Missed)] {
            let task = Task::arena(a.arena.clone(), instruction);
            let mut ep = Episode::with_task(&spec, task, QuadrotorParams::default()).unwrap();
            ep.step(&velocity(0.0, true)).unwrap();
            assert_eq!(ep.outcome(), Some(want));
        }
        // Flying on from the start never ends as leaving a path (a wall may end it first).
        let task = Task::arena(
            a.arena.clone(),
            Instruction::free("fly", a.instruction.start(), a.instruction.start_yaw),
        );
        let mut ep = Episode::with_task(&spec, task, QuadrotorParams::default()).unwrap();
        for _ in 0..30 {
            ep.step(&velocity(1.0, false)).unwrap();
        }
        assert_ne!(ep.outcome(), Some(Outcome::LeftPath));
    }
}
