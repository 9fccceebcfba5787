//! Where each frame of a flight looks and how the maps line up with the drone: the global
//! grid over a world, one step's projection and map transforms, and a whole flight's
//! observed-region masks and visitation labels.

use aviary_proto::Point2;
use aviary_sim::episode::vision::VisionConfig;
use aviary_sim::math::{DVec2, DVec3, quat_from_ypr};
use aviary_sim::render::Camera;
use burn::tensor::{Device, Tensor, TensorData};

use super::feature_net::FeatureNet;
use super::integrator::wedge_cells;
use super::labels::goal_label;
use super::oracle_data::OracleEpisode;
use super::stage1_config::{NearField, Stage1Config, TrajectoryLabel, drif_near_field_disc};
use super::visitation::label_batch;
use crate::ground_map::grid::MapGrid;
use crate::ground_map::projection::{BilinearSampler, ProjectionPlan, map_transform};

/// The global grid over a world's area (square, `cells` across the longer side).
pub fn global_grid(cfg: &Stage1Config, bounds_min: Point2, bounds_max: Point2) -> MapGrid {
    let side = (bounds_max[0] - bounds_min[0]).max(bounds_max[1] - bounds_min[1]);
    MapGrid::global(
        DVec2::new(bounds_min[0], bounds_min[1]),
        side,
        cfg.global_cells,
    )
}

/// Where one frame looks and how the map lines up with the drone at that moment.
#[derive(Debug, Clone)]
pub struct StepGeometry {
    /// The egocentric grid (centred on the drone, facing its yaw).
    pub ego: MapGrid,
    /// The frame's projection onto the global grid.
    pub plan: ProjectionPlan,
    /// The global-to-egocentric resampling.
    pub to_ego: BilinearSampler,
    /// What this frame adds to the observed-so-far coverage of the global map: the image's
    /// coverage, and the near-field wedge at this pose when `near_field` is `every-frame`.
    pub observed: Vec<f32>,
}

impl StepGeometry {
    /// The geometry of a frame taken at `pose` (x, y, z metres, yaw, pitch, roll radians;
    /// world ENU) under `vision`'s camera.
    pub fn new(
        cfg: &Stage1Config,
        global: &MapGrid,
        pose: [f32; 6],
        vision: &VisionConfig,
    ) -> Self {
        let p = pose.map(f64::from);
        let camera = Camera::on_body(
            vision.intrinsics,
            &vision.mount,
            DVec3::new(p[0], p[1], p[2]),
            quat_from_ypr(p[3], p[4], p[5]),
        );
        let feature_size = (
            vision.intrinsics.width as usize / FeatureNet::DOWNSCALE,
            vision.intrinsics.height as usize / FeatureNet::DOWNSCALE,
        );
        let plan = ProjectionPlan::new(global, &camera, feature_size, FeatureNet::DOWNSCALE as f64);
        let ego = MapGrid::egocentric(global, cfg.ego_cells, DVec2::new(p[0], p[1]), p[3]);
        let to_ego = map_transform(global, &ego);
        let mut observed = plan.coverage();
        if cfg.near_field == NearField::EveryFrame {
            accumulate(
                &mut observed,
                &wedge_with_disc(global, pose, cfg.near_field_disc_cells),
            );
        }
        Self {
            ego,
            plan,
            to_ego,
            observed,
        }
    }
}

/// Accumulates one frame's coverage into the observed-so-far map.
pub(super) fn accumulate(acc: &mut [f32], frame: &[f32]) {
    for (a, c) in acc.iter_mut().zip(frame) {
        *a = (*a + c).clamp(0.0, 1.0);
    }
}

/// Where every step of an episode looks and how its maps line up (all CPU geometry).
#[derive(Debug, Clone)]
pub struct EpisodeGeometry {
    /// The global grid over the world.
    pub global: MapGrid,
    /// Per step.
    pub steps: Vec<StepGeometry>,
    /// Accumulated coverage of the global map after each step (start wedge included).
    pub coverage: Vec<Vec<f32>>,
    /// The start marker on the global map (the start wedge).
    pub start: Vec<f32>,
    /// What the trajectory labels cover.
    pub trajectory_label: TrajectoryLabel,
}

impl EpisodeGeometry {
    /// The geometry of `ep`'s recorded steps under `vision`'s camera.
    pub fn new(cfg: &Stage1Config, ep: &OracleEpisode, vision: &VisionConfig) -> Self {
        let global = global_grid(cfg, ep.bounds_min, ep.bounds_max);
        let start = wedge(
            &global,
            ep.steps.first().map(|s| s.pose).unwrap_or_default(),
        );
        let mut acc = start.clone();
        let mut steps = Vec::with_capacity(ep.steps.len());
        let mut coverage = Vec::with_capacity(ep.steps.len());
        for s in &ep.steps {
            let step = StepGeometry::new(cfg, &global, s.pose, vision);
            accumulate(&mut acc, &step.observed);
            coverage.push(acc.clone());
            steps.push(step);
        }
        Self {
            global,
            steps,
            coverage,
            start,
            trajectory_label: cfg.trajectory_label,
        }
    }

    /// The trajectory and goal labels `[steps, ego_cells^2 + 1]` of each step, in its
    /// egocentric frame, masked by the coverage observed so far.
    pub fn labels(&self, ep: &OracleEpisode, device: &Device) -> (Tensor<2>, Tensor<2>) {
        let mut traj = Vec::with_capacity(self.steps.len());
        let mut goal = Vec::with_capacity(self.steps.len());
        for (step, cov) in self.steps.iter().zip(&self.coverage) {
            let ego_cov = step.to_ego.sample_plane(cov);
            traj.push(self.trajectory_label.label(&step.ego, &ep.path, &ego_cov));
            goal.push(goal_label(&step.ego, &ep.path, &ego_cov));
        }
        (
            label_batch(&traj.iter().collect::<Vec<_>>(), device),
            label_batch(&goal.iter().collect::<Vec<_>>(), device),
        )
    }

    /// Each step's egocentric coverage (observed so far) and inside-the-world maps,
    /// `[steps, cells, cells]` each.
    pub fn ego_structure(&self, device: &Device) -> (Tensor<3>, Tensor<3>) {
        let mut cov = Vec::new();
        let mut inside = Vec::new();
        let mut e = 1;
        for (step, c) in self.steps.iter().zip(&self.coverage) {
            e = step.ego.cells;
            cov.extend(step.to_ego.sample_plane(c));
            inside.extend(step.to_ego.coverage());
        }
        let t = self.steps.len();
        (
            Tensor::from_data(TensorData::new(cov, [t, e, e]), device),
            Tensor::from_data(TensorData::new(inside, [t, e, e]), device),
        )
    }
}

/// The near-field wedge of a drone at `pose` (drif: 43 degrees half-angle, 8 cells deep, a
/// 2-cell disc around the drone).
pub(super) fn wedge(grid: &MapGrid, pose: [f32; 6]) -> Vec<f32> {
    wedge_with_disc(grid, pose, drif_near_field_disc())
}

/// drif's wedge with a disc of `disc` cells around the drone.
pub(super) fn wedge_with_disc(grid: &MapGrid, pose: [f32; 6], disc: f64) -> Vec<f32> {
    let xy = DVec2::new(f64::from(pose[0]), f64::from(pose[1]));
    wedge_cells(grid, xy, f64::from(pose[3]), 43f64.to_radians(), 8.0, disc)
}
