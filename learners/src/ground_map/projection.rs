//! Inverse pinhole projection of map cells onto a frame's feature map (REFERENCE.md A2): each
//! cell's centre on the ground is projected into the camera with the same function the
//! renderer draws with ([`Camera::project`]), and the feature map is sampled there bilinearly.
//! Cells that fall outside the image get nothing; the coverage of a frame is the same sampling
//! of an all-ones image (1 inside, fractional at the border, 0 outside or behind the camera).
//!
//! The sampling is a fixed sparse linear map from features to cells (four taps and weights
//! per cell, computed once per frame on the CPU from the pose), applied with tensor gathers,
//! so it is differentiable in the features.

use aviary_sim::math::DVec2;
use aviary_sim::render::Camera;
use burn::tensor::{Device, Int, Tensor, TensorData};

use super::grid::MapGrid;
use crate::ops;

/// A fixed bilinear resampling from a `[c, h, w]` source onto a list of points: four taps and
/// weights per point, applied with tensor gathers (so differentiable in the source). Points
/// outside the source get nothing; each point's coverage is the sum of its in-source weights.
#[derive(Debug, Clone, PartialEq)]
pub struct BilinearSampler {
    /// Source width and height, pixels.
    pub source_size: (usize, usize),
    /// Per tap (4) and point: flat index `y * width + x` into the source.
    taps: [Vec<i64>; 4],
    /// Per tap and point: bilinear weight (0 for taps outside the source).
    weights: [Vec<f32>; 4],
}

impl BilinearSampler {
    /// Samples at `points`, in source pixel coordinates where pixel `(x, y)`'s centre is at
    /// `(x, y)`; `None` points get nothing.
    pub fn new(points: &[Option<DVec2>], source_size: (usize, usize)) -> Self {
        let (w, h) = source_size;
        let mut taps: [Vec<i64>; 4] = Default::default();
        let mut weights: [Vec<f32>; 4] = Default::default();
        for p in points {
            let (x0, y0, ax, ay) = match p {
                Some(p) if p.x.is_finite() && p.y.is_finite() => {
                    let (x0, y0) = (p.x.floor(), p.y.floor());
                    (x0, y0, p.x - x0, p.y - y0)
                }
                _ => (-10.0, -10.0, 0.0, 0.0),
            };
            let corners = [
                (x0, y0, (1.0 - ax) * (1.0 - ay)),
                (x0 + 1.0, y0, ax * (1.0 - ay)),
                (x0, y0 + 1.0, (1.0 - ax) * ay),
                (x0 + 1.0, y0 + 1.0, ax * ay),
            ];
            for (k, (x, y, wt)) in corners.into_iter().enumerate() {
                let inside = x >= 0.0 && y >= 0.0 && x < w as f64 && y < h as f64;
                taps[k].push(if inside {
                    y as i64 * w as i64 + x as i64
                } else {
                    0
                });
                weights[k].push(if inside { wt as f32 } else { 0.0 });
            }
        }
        Self {
            source_size,
            taps,
            weights,
        }
    }

    /// Number of points.
    pub fn points(&self) -> usize {
        self.taps[0].len()
    }

    /// Each point's coverage, 0..=1.
    pub fn coverage(&self) -> Vec<f32> {
        (0..self.points())
            .map(|i| self.weights.iter().map(|w| w[i]).sum())
            .collect()
    }

    /// Samples one plane `source` (`h * w` values, row-major) at every point, on the CPU.
    pub fn sample_plane(&self, source: &[f32]) -> Vec<f32> {
        (0..self.points())
            .map(|i| {
                (0..4)
                    .map(|k| {
                        let v = source.get(self.taps[k][i] as usize).copied().unwrap_or(0.0);
                        self.weights[k][i] * v
                    })
                    .sum()
            })
            .collect()
    }

    /// Samples `source` `[c, h, w]` at every point: `[c, points]`.
    pub fn sample(&self, source: Tensor<3>) -> Tensor<2> {
        let [c, h, w] = source.dims();
        let device = source.device();
        let n = self.points();
        let taps: Vec<i64> = self.taps.concat();
        let weights: Vec<f32> = self.weights.concat();
        let taps = Tensor::<2, Int>::from_data(TensorData::new(taps, [4, n]), &device);
        let weights = Tensor::<2>::from_data(TensorData::new(weights, [4, n]), &device);
        ops::gather_weighted(source.reshape([c, h * w]), taps, weights)
    }
}

/// The bilinear taps of every cell of a grid into one frame's feature map.
#[derive(Debug, Clone, PartialEq)]
pub struct ProjectionPlan {
    /// Image pixels per feature pixel (drif's feature net: 4).
    pub downscale: f64,
    /// Image coordinates `(u, v)` (pixels, continuous, the image's top-left corner at 0) of
    /// each cell centre, where it is in front of the camera.
    pub uv: Vec<Option<DVec2>>,
    /// The sampling of the feature map.
    pub sampler: BilinearSampler,
}

impl ProjectionPlan {
    /// The plan for `grid` seen by `camera`, whose image is sampled through a feature map of
    /// `feature_size` (width, height) at `downscale` image pixels per feature pixel.
    pub fn new(
        grid: &MapGrid,
        camera: &Camera,
        feature_size: (usize, usize),
        downscale: f64,
    ) -> Self {
        let uv: Vec<Option<DVec2>> = grid
            .ground_points()
            .into_iter()
            .map(|p| camera.project(p).map(|(uv, _)| uv))
            .collect();
        // Feature pixel k covers image pixels [k s, (k + 1) s): its centre is at k + 0.5.
        let points: Vec<Option<DVec2>> = uv
            .iter()
            .map(|uv| uv.map(|uv| uv / downscale - DVec2::splat(0.5)))
            .collect();
        Self {
            downscale,
            sampler: BilinearSampler::new(&points, feature_size),
            uv,
        }
    }

    /// Number of cells.
    pub fn cells(&self) -> usize {
        self.uv.len()
    }

    /// The frame's coverage of each cell, 0..=1.
    pub fn coverage(&self) -> Vec<f32> {
        self.sampler.coverage()
    }

    /// The coverage as a `[n, n]` tensor for a grid of `n x n` cells.
    pub fn coverage_map(&self, n: usize, device: &Device) -> Tensor<2> {
        Tensor::from_data(TensorData::new(self.coverage(), [n, n]), device)
    }

    /// Samples `features` `[c, h, w]` at every cell: `[c, cells]`.
    pub fn sample(&self, features: Tensor<3>) -> Tensor<2> {
        self.sampler.sample(features)
    }

    /// Samples `features` `[c, h, w]` onto a grid of `n x n` cells: `[c, n, n]`.
    pub fn sample_map(&self, features: Tensor<3>, n: usize) -> Tensor<3> {
        let c = features.dims()[0];
        self.sample(features).reshape([c, n, n])
    }
}

/// The resampling of maps on grid `from` onto grid `to` (global <-> egocentric): each cell of
/// `to` reads `from` bilinearly at its centre; cells off `from` read nothing.
pub fn map_transform(from: &MapGrid, to: &MapGrid) -> BilinearSampler {
    let mut points = Vec::with_capacity(to.len());
    for r in 0..to.cells {
        for c in 0..to.cells {
            // Grid coordinates put cell centres at i + 0.5; pixel coordinates at i.
            let g = from.to_grid(to.cell_centre(r, c));
            points.push(Some(DVec2::new(g.y - 0.5, g.x - 0.5)));
        }
    }
    BilinearSampler::new(&points, (from.cells, from.cells))
}

#[cfg(test)]
mod tests {
    use super::*;
    use aviary_sim::math::DVec3;
    use aviary_sim::render::Intrinsics;

    fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        crate::tensors::to_vec(t).unwrap_or_default()
    }

    #[test]
    fn a_ground_point_ahead_projects_below_the_centre_by_the_pinhole_formula() {
        // Camera 0.7 m up, level, facing +x: a ground point d metres ahead is at
        // v = H/2 + f h / d on the image's vertical centre line.
        let k = Intrinsics::default();
        let cam = Camera::looking(k, DVec3::new(0.0, 0.0, 0.7), 0.0, 0.0);
        let grid = MapGrid {
            cells: 1,
            cell_m: 0.1,
            centre: DVec2::new(2.0, 0.0),
            yaw: 0.0,
        };
        let plan = ProjectionPlan::new(&grid, &cam, (32, 24), 4.0);
        let uv = plan.uv[0].unwrap_or_default();
        let f = k.focal();
        assert!((uv.x - 64.0).abs() < 1e-9, "{uv}");
        assert!((uv.y - (48.0 + f * 0.7 / 2.0)).abs() < 1e-9, "{uv}");
        assert!((plan.coverage()[0] - 1.0).abs() < 1e-6);
    }

    #[test]
    fn sampling_is_bilinear_and_cells_out_of_view_get_nothing() {
        let device = Device::flex();
        let k = Intrinsics::default();
        let cam = Camera::looking(k, DVec3::new(0.0, 0.0, 0.7), 0.0, 0.0);
        // A 4x4 grid around the drone: the cells behind the camera are not seen.
        let grid = MapGrid {
            cells: 4,
            cell_m: 1.0,
            centre: DVec2::new(0.0, 0.0),
            yaw: 0.0,
        };
        let plan = ProjectionPlan::new(&grid, &cam, (32, 24), 4.0);
        let cov = plan.coverage();
        // A feature map that is x + 100 y in feature pixels: bilinear sampling returns exactly
        // that linear function at the cell's feature coordinates.
        let (w, h) = (32usize, 24usize);
        let data: Vec<f32> = (0..h)
            .flat_map(|y| (0..w).map(move |x| x as f32 + 100.0 * y as f32))
            .collect();
        let feats = Tensor::<3>::from_data(TensorData::new(data, [1, h, w]), &device);
        let s = values(plan.sample(feats));
        let mut seen = 0;
        for (i, uv) in plan.uv.iter().enumerate() {
            let row = i / 4;
            let col = i % 4;
            let ahead = grid.cell_centre(row, col).x > 0.0;
            if !ahead {
                assert_eq!(cov[i], 0.0, "cell {i} behind the camera is covered");
                assert_eq!(s[i], 0.0);
                continue;
            }
            if (cov[i] - 1.0).abs() < 1e-6 {
                let f = uv.unwrap_or_default() / 4.0 - DVec2::splat(0.5);
                let want = f.x + 100.0 * f.y;
                assert!(
                    (f64::from(s[i]) - want).abs() < 1e-3,
                    "cell {i}: {} vs {want}",
                    s[i]
                );
                seen += 1;
            }
        }
        assert!(seen >= 1, "no cell fully in view: {cov:?}");
    }

    #[test]
    fn global_and_egocentric_maps_resample_into_each_other() {
        let device = Device::flex();
        let global = MapGrid::global(DVec2::ZERO, 4.7, 32);
        // A map whose value is the cell's world x coordinate.
        let values_x: Vec<f32> = (0..global.len())
            .map(|i| global.cell_centre(i / 32, i % 32).x as f32)
            .collect();
        let src = Tensor::<3>::from_data(TensorData::new(values_x, [1, 32, 32]), &device);
        let ego = MapGrid::egocentric(&global, 16, DVec2::new(2.0, 2.5), 0.7);
        let t = map_transform(&global, &ego);
        let out = values(t.sample(src));
        let cov = t.coverage();
        for i in 0..ego.len() {
            if (cov[i] - 1.0).abs() < 1e-6 {
                let want = ego.cell_centre(i / 16, i % 16).x as f32;
                assert!(
                    (out[i] - want).abs() < 1e-4,
                    "cell {i}: {} vs {want}",
                    out[i]
                );
            }
        }
        assert!(
            cov.iter().all(|c| (c - 1.0).abs() < 1e-6),
            "the ego map lies inside the world"
        );
        // An egocentric map twice the world's extent reaches beyond it: those cells get nothing.
        let wide = MapGrid::egocentric(&global, 64, DVec2::new(0.5, 0.5), 0.0);
        let cov = map_transform(&global, &wide).coverage();
        assert_eq!(cov[0], 0.0);
        assert!(cov.contains(&1.0));
    }

    #[test]
    fn the_sampling_is_differentiable_in_the_features() {
        let device = Device::flex().autodiff();
        let k = Intrinsics::default();
        let cam = Camera::looking(k, DVec3::new(0.0, 0.0, 0.7), 0.0, 0.0);
        let grid = MapGrid {
            cells: 1,
            cell_m: 0.1,
            centre: DVec2::new(2.0, 0.0),
            yaw: 0.0,
        };
        let plan = ProjectionPlan::new(&grid, &cam, (32, 24), 4.0);
        let feats = Tensor::<3>::ones([2, 24, 32], &device).require_grad();
        let out = plan.sample(feats.clone()).sum();
        let grads = out.backward();
        let g = feats.grad(&grads).map(values).unwrap_or_default();
        let total: f32 = g.iter().sum();
        // Each channel's weights sum to the cell's coverage (1 here).
        assert!((total - 2.0).abs() < 1e-5, "gradient mass {total}");
        assert_eq!(
            g.iter().filter(|v| **v != 0.0).count(),
            8,
            "4 taps x 2 channels"
        );
    }
}
