//! The orchard teacher that image policies learn from: a counter-clockwise search orbit
//! around the target tree until the fruit has been seen in the camera, then DDP plans to the
//! pre-grasp pose from the privileged state.
//!
//! Why not DDP from the first frame: where the fruit is hidden (far side of the canopy), the
//! plain DDP teacher goes round whichever side is shorter, which the student cannot see; its
//! labels would then be a coin toss for identical images. Searching in one fixed direction
//! until the fruit shows up gives labels a camera-only student can learn, and the search is
//! the emergent exploration the thesis reports for trees without fruit.
//!
//! Measured with rendered visibility (`aviary eval orchard --policy teacher`, 100 hidden
//! evaluation episodes): 51% reached while the generator still placed fruit buried in leaves
//! from every side; 92% once hidden fruit is guaranteed visible from the search ring at the
//! start height. The misses hang above the orbit, which sinks about 5 cm/s: each fresh plan
//! starts from the current height and so forgets the tracker's sag in the turn. An orbit
//! pinned to the canopy's height reached 100%, but the two default runs trained on it gave
//! students that hardly searched (44 and 50 degrees of no-fruit coverage, against 231 with
//! this orbit), so the search keeps the current height.

use aviary_proto::{Pose, PoseIncrement};
use serde::{Deserialize, Serialize};

use crate::control::{Reference, ReferenceSample};
use crate::episode::{Episode, Task};

use super::ddp::DdpParams;
use super::labels::waypoints_from_reference;
use super::orchard_teacher;

/// Waypoint labels: three increments 0.5 s apart (the thesis's network outputs).
pub const LABEL_COUNT: usize = 3;
/// Time between labelled waypoints, seconds.
pub const LABEL_PERIOD_S: f64 = 0.5;
/// The teacher replans when the drone is this far from its reference, metres.
const REPLAN_DISTANCE_M: f64 = 0.3;

/// Parameters of the searching teacher.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
#[schema(default)]
pub struct SearchingTeacherParams {
    /// The DDP teacher's parameters.
    pub ddp: DdpParams,
    /// Speed along the search orbit, m/s.
    pub search_speed_mps: f64,
    /// Distance of the search orbit outside the leafy canopy, metres.
    pub search_clearance_m: f64,
}

impl Default for SearchingTeacherParams {
    fn default() -> Self {
        Self {
            ddp: DdpParams::default(),
            search_speed_mps: 0.7,
            search_clearance_m: 0.35,
        }
    }
}

/// What the teacher is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TeacherMode {
    /// Orbiting the target tree, looking for the fruit.
    Search,
    /// Flying DDP plans to the pre-grasp pose.
    Approach,
}

/// The teacher of one episode (it remembers whether the fruit has been seen).
#[derive(Debug, Clone)]
pub struct SearchingTeacher {
    params: SearchingTeacherParams,
    seen: bool,
    plan: Option<(TeacherMode, Reference)>,
}

impl SearchingTeacher {
    /// A teacher that has not seen the fruit yet.
    pub fn new(params: SearchingTeacherParams) -> Self {
        Self {
            params,
            seen: false,
            plan: None,
        }
    }

    /// Whether the fruit has been seen in this episode.
    pub fn seen(&self) -> bool {
        self.seen
    }

    /// The reference to fly and its waypoint labels, given whether the fruit is visible in the
    /// current frame. Keeps its plan while the drone tracks it.
    pub fn act(&mut self, ep: &Episode, fruit_visible: bool) -> (Reference, Vec<PoseIncrement>) {
        self.seen |= fruit_visible;
        let mode = mode_for(ep, self.seen);
        let s = ep.quadrotor().state();
        let t = ep.time();
        // The search is replanned from the current state at every step, so the teacher flies
        // exactly what its labels say and DAgger's labels from any state (a fresh plan) are
        // the same function; DDP approaches are kept while tracked (they are costlier and a
        // fresh one agrees with the kept one to a few centimetres).
        let stale = match &self.plan {
            None => true,
            Some((m, r)) => {
                *m != mode
                    || mode == TeacherMode::Search
                    || (r.sample(t).position - s.position).length() > REPLAN_DISTANCE_M
            }
        };
        if stale {
            self.plan = Some((mode, plan(ep, mode, &self.params)));
        }
        let reference = match &self.plan {
            Some((_, r)) => r.clone(),
            None => Reference::hold(s.position, ep.pose().yaw),
        };
        let labels = labels_along(ep, &reference);
        (reference, labels)
    }

    /// The labels of the episode's current state for a teacher that has (or has not) seen
    /// the fruit, planned afresh from that state: how DAgger labels the states a student
    /// visits.
    pub fn label(ep: &Episode, seen: bool, params: &SearchingTeacherParams) -> Vec<PoseIncrement> {
        let reference = plan(ep, mode_for(ep, seen), params);
        labels_along(ep, &reference)
    }
}

fn mode_for(ep: &Episode, seen: bool) -> TeacherMode {
    let has_fruit = matches!(ep.task(), Task::Orchard(o) if o.orchard.fruit.is_some());
    if seen && has_fruit {
        TeacherMode::Approach
    } else {
        TeacherMode::Search
    }
}

fn plan(ep: &Episode, mode: TeacherMode, params: &SearchingTeacherParams) -> Reference {
    let s = ep.quadrotor().state();
    let pose: Pose = ep.pose();
    let t = ep.time();
    let Task::Orchard(o) = ep.task() else {
        return Reference::hold(s.position, pose.yaw);
    };
    let orbit = || {
        let start = ReferenceSample {
            position: s.position,
            velocity: s.velocity,
            yaw: pose.yaw,
            yaw_rate: (s.attitude * s.angular_velocity).z,
            ..Default::default()
        };
        orchard_teacher::orbit_from(
            &o.orchard,
            t,
            &start,
            params.search_speed_mps,
            params.search_clearance_m,
        )
    };
    match mode {
        TeacherMode::Search => orbit(),
        TeacherMode::Approach => {
            let radius = ep.quadrotor().params().collision_radius_m;
            match orchard_teacher::plan(
                &o.orchard,
                &params.ddp,
                t,
                s.position,
                s.velocity,
                pose.yaw,
                radius,
            ) {
                Some(p) => p.reference,
                None => orbit(),
            }
        }
    }
}

fn labels_along(ep: &Episode, reference: &Reference) -> Vec<PoseIncrement> {
    let g = ep.quadrotor().params().gravity;
    waypoints_from_reference(
        reference,
        ep.time(),
        &ep.pose(),
        LABEL_COUNT,
        LABEL_PERIOD_S,
        g,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::episode::Command;
    use crate::world::occlusion::fruit_occlusion;
    use aviary_proto::{Action, EpisodeSpec, OrchardScenario, PolicySpec, WorldSpec};

    fn orchard(scenario: OrchardScenario, seed: u64) -> Episode {
        let world = WorldSpec::orchard(scenario);
        Episode::new(&EpisodeSpec::new(world, seed, PolicySpec::Hover)).expect("episode")
    }

    /// Visibility from the simulator's occlusion rays (the renderer's mask in real use).
    fn visible(ep: &Episode) -> bool {
        let Task::Orchard(o) = ep.task() else {
            return false;
        };
        o.orchard.fruit.is_some_and(|f| {
            let occ = fruit_occlusion(
                &o.orchard.world,
                (ep.quadrotor().state().position, ep.pose().yaw),
                f.position,
                f.radius,
                f.object_id,
            );
            occ.in_view && occ.fraction < 0.98
        })
    }

    fn fly(ep: &mut Episode, teacher: &mut SearchingTeacher) {
        while ep.outcome().is_none() {
            let v = visible(ep);
            let (reference, increments) = teacher.act(ep, v);
            let label = Action::Waypoints {
                increments,
                period_s: LABEL_PERIOD_S,
            };
            ep.step(&Command::Reference { reference, label })
                .expect("step");
        }
    }

    #[test]
    fn without_fruit_it_circles_the_tree_counter_clockwise() {
        let mut ep = orchard(OrchardScenario::NoFruit, 4);
        let mut teacher = SearchingTeacher::new(SearchingTeacherParams::default());
        fly(&mut ep, &mut teacher);
        let s = ep.summary();
        assert!(!teacher.seen());
        let coverage = s.angular_coverage_rad.expect("coverage");
        assert!(coverage > 2.0, "covered {coverage} rad");
        // Counter-clockwise: the azimuth around the tree grows.
        let Task::Orchard(o) = ep.task() else {
            unreachable!()
        };
        let c = o.orchard.target().base;
        let path = ep.record().trajectory;
        let az = |p: [f64; 3]| (p[1] - c.y).atan2(p[0] - c.x);
        let (a0, a1) = (az(path[30].pose.position), az(path[60].pose.position));
        assert!(
            crate::math::wrap_angle(a1 - a0) > 0.0,
            "azimuth {a0} -> {a1}"
        );
    }

    #[test]
    fn the_search_orbit_holds_its_height() {
        // Replanned every step, the orbit once restarted the turn from rest each time and the
        // drone sank about 1.1 m over a 20 s search; now only joining the orbit costs height.
        for seed in 0..3 {
            let mut ep = orchard(OrchardScenario::NoFruit, seed);
            let z0 = ep.quadrotor().state().position.z;
            let mut teacher = SearchingTeacher::new(SearchingTeacherParams::default());
            fly(&mut ep, &mut teacher);
            let lowest = ep
                .record()
                .trajectory
                .iter()
                .map(|p| p.pose.position[2])
                .fold(f64::INFINITY, f64::min);
            assert!(
                z0 - lowest < 0.25,
                "seed {seed}: sank from {z0} to {lowest}"
            );
        }
    }

    #[test]
    fn it_searches_until_the_fruit_shows_then_reaches_it() {
        let mut successes = 0;
        for seed in 0..6 {
            let mut ep = orchard(OrchardScenario::Hidden, seed);
            let mut teacher = SearchingTeacher::new(SearchingTeacherParams::default());
            fly(&mut ep, &mut teacher);
            successes += usize::from(ep.summary().success);
        }
        assert!(successes >= 5, "{successes}/6 hidden fruit reached");
    }
}
