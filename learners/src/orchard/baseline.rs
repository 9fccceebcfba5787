//! The naive baseline the student must beat: fly straight along the camera ray through the
//! centroid of the fruit's last (ground-truth) mask, facing it, and hover once the fruit looks
//! as large as it does from the pre-grasp pose. It never searches: with no fruit seen yet it
//! hovers.

use aviary_proto::{Action, PoseIncrement};
use aviary_sim::episode::vision::BatchImagePolicy;
use aviary_sim::episode::{Command, Episode, Task};
use aviary_sim::render::{Frame, Intrinsics};

use super::policy::WAYPOINT_PERIOD_S;
use super::teacher_data::fruit_id;

/// Approach speed along the ray, m/s.
const SPEED_MPS: f64 = 0.6;

/// The baseline over a batch of episodes.
pub struct NaiveBaseline {
    intrinsics: Intrinsics,
    /// Last seen direction of the fruit per episode: (world yaw, elevation up), radians.
    last_ray: Vec<Option<(f64, f64)>>,
}

impl NaiveBaseline {
    /// A baseline for `episodes` episodes seen through `intrinsics` (a level camera).
    pub fn new(intrinsics: Intrinsics, episodes: usize) -> Self {
        Self {
            intrinsics,
            last_ray: vec![None; episodes],
        }
    }

    fn focal_px(&self) -> f64 {
        0.5 * f64::from(self.intrinsics.width) / (0.5 * self.intrinsics.hfov_rad).tan()
    }
}

/// The fruit's pixel area at the pre-grasp distance for a camera of focal length `f` pixels.
fn pre_grasp_area_px(ep: &Episode, f: f64) -> Option<f64> {
    let Task::Orchard(o) = ep.task() else {
        return None;
    };
    let fruit = o.orchard.fruit?;
    let r = f * fruit.radius / o.orchard.config.standoff_m;
    Some(std::f64::consts::PI * r * r)
}

impl BatchImagePolicy for NaiveBaseline {
    fn act_batch(
        &mut self,
        ids: &[usize],
        episodes: &[&Episode],
        frames: &[Frame],
    ) -> Vec<Command> {
        let f = self.focal_px();
        let (cx, cy) = (
            0.5 * f64::from(self.intrinsics.width),
            0.5 * f64::from(self.intrinsics.height),
        );
        ids.iter()
            .zip(episodes)
            .zip(frames)
            .map(|((&i, ep), frame)| {
                let id = fruit_id(ep);
                let area = id.map_or(0, |id| frame.pixels_of(id)) as f64;
                if let Some((u, v)) = id.and_then(|id| frame.centroid_of(id)) {
                    let yaw = ep.pose().yaw + (cx - u).atan2(f);
                    self.last_ray[i] = Some((yaw, (cy - v).atan2(f)));
                }
                let big = pre_grasp_area_px(ep, f).is_some_and(|a| area >= a);
                match self.last_ray[i] {
                    Some((yaw, elevation)) if !big => {
                        let bearing = aviary_sim::math::wrap_angle(yaw - ep.pose().yaw);
                        let increments = (1..=3)
                            .map(|k| {
                                let d = SPEED_MPS * WAYPOINT_PERIOD_S * k as f64;
                                PoseIncrement {
                                    dx: d * elevation.cos() * bearing.cos(),
                                    dy: d * elevation.cos() * bearing.sin(),
                                    dz: d * elevation.sin(),
                                    dyaw: bearing,
                                    ..PoseIncrement::default()
                                }
                            })
                            .collect();
                        Command::Action(Action::Waypoints {
                            increments,
                            period_s: WAYPOINT_PERIOD_S,
                        })
                    }
                    _ => Command::Action(Action::Hover),
                }
            })
            .collect()
    }
}
