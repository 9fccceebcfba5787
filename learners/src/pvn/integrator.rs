//! The leaky integrator of PVN2's Stage 1 (REFERENCE.md A2): each frame's projected features
//! blend into the map where the frame sees, and cells it does not see keep their value:
//! `map = (1 - l) map + l (obs * cov) + l (map * (1 - cov))`, `l = 0.2`; the accumulated
//! coverage is `clamp(acc + cov, 0, 1)`. A wedge in front of the drone and a disc around it
//! (the near field a level camera never images) count as observed, at the start pose and, by
//! default, at every frame's pose (`Stage1Config::near_field`).

use burn::tensor::{Device, Tensor, TensorData};

use crate::ground_map::grid::MapGrid;

/// The integrator's state: features `[c, n, n]` and accumulated coverage `[n, n]` in [0, 1].
#[derive(Debug, Clone)]
pub struct IntegratedMap {
    /// Accumulated features.
    pub features: Tensor<3>,
    /// Accumulated coverage.
    pub coverage: Tensor<2>,
}

/// The leaky integrator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LeakyIntegrator {
    /// Blend rate of a new observation, 0..=1 (drif: 0.2).
    pub lambda: f32,
}

impl Default for LeakyIntegrator {
    fn default() -> Self {
        Self { lambda: 0.2 }
    }
}

impl LeakyIntegrator {
    /// An empty map of `channels` over an `n x n` grid: zero features, `start` coverage.
    pub fn empty(channels: usize, start: Tensor<2>) -> IntegratedMap {
        let [n, m] = start.dims();
        let device = start.device();
        IntegratedMap {
            features: Tensor::zeros([channels, n, m], &device),
            coverage: start,
        }
    }

    /// Blends one frame's projected features `obs` `[c, n, n]` seen with coverage `cov`
    /// `[n, n]` into `map`. Differentiable in `obs` and in the map's features.
    pub fn step(&self, map: IntegratedMap, obs: Tensor<3>, cov: Tensor<2>) -> IntegratedMap {
        let features = self.blend(map.features, obs, cov.clone());
        let coverage = (map.coverage + cov).clamp(0.0, 1.0);
        IntegratedMap { features, coverage }
    }

    /// The feature update of [`LeakyIntegrator::step`] alone: `features` `[c, n, n]` after
    /// seeing `obs` with coverage `cov` `[n, n]`.
    pub fn blend(&self, features: Tensor<3>, obs: Tensor<3>, cov: Tensor<2>) -> Tensor<3> {
        let l = self.lambda;
        let [n, m] = cov.dims();
        let c3 = cov.reshape([1, n, m]);
        features.clone().mul_scalar(1.0 - l)
            + obs.mul(c3.clone()).mul_scalar(l)
            + features.mul(c3.neg().add_scalar(1.0)).mul_scalar(l)
    }
}

/// The start region counted as observed (REFERENCE.md A2): cells of `grid` within `radius`
/// cells of the drone at `position` and within `half_angle` of its heading `yaw`, plus a disc
/// of `disc` cells around it, as a `[n, n]` mask of 0 and 1.
pub fn start_wedge(
    grid: &MapGrid,
    position: aviary_sim::math::DVec2,
    yaw: f64,
    half_angle: f64,
    radius: f64,
    disc: f64,
    device: &Device,
) -> Tensor<2> {
    let n = grid.cells;
    let v = wedge_cells(grid, position, yaw, half_angle, radius, disc);
    Tensor::from_data(TensorData::new(v, [n, n]), device)
}

/// [`start_wedge`]'s mask as row-major values, for any pose of the drone.
pub fn wedge_cells(
    grid: &MapGrid,
    position: aviary_sim::math::DVec2,
    yaw: f64,
    half_angle: f64,
    radius: f64,
    disc: f64,
) -> Vec<f32> {
    let n = grid.cells;
    let mut v = vec![0.0f32; n * n];
    for r in 0..n {
        for c in 0..n {
            let d = (grid.cell_centre(r, c) - position) / grid.cell_m;
            let dist = d.length();
            let bearing = aviary_proto::pose::wrap_angle(d.y.atan2(d.x) - yaw);
            if dist <= disc || (dist <= radius && bearing.abs() <= half_angle) {
                v[r * n + c] = 1.0;
            }
        }
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;
    use aviary_sim::math::DVec2;

    fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        crate::tensors::to_vec(t).unwrap_or_default()
    }

    #[test]
    fn unseen_cells_keep_their_value_and_seen_ones_blend_in() {
        let device = Device::flex();
        let integ = LeakyIntegrator::default();
        let start = Tensor::<2>::zeros([2, 2], &device);
        let mut map = LeakyIntegrator::empty(1, start);
        map.features = Tensor::from_data(
            TensorData::new(vec![1.0f32, 2.0, 3.0, 4.0], [1, 2, 2]),
            &device,
        );
        let obs = Tensor::<3>::from_data(TensorData::new(vec![10.0f32; 4], [1, 2, 2]), &device);
        // Cell 0 fully seen, cell 1 half seen, cells 2 and 3 not seen.
        let cov = Tensor::<2>::from_data(
            TensorData::new(vec![1.0f32, 0.5, 0.0, 0.0], [2, 2]),
            &device,
        );
        let out = integ.step(map, obs, cov.clone());
        let f = values(out.features);
        assert!((f[0] - (0.8 * 1.0 + 0.2 * 10.0)).abs() < 1e-6, "{f:?}");
        assert!(
            (f[1] - (0.8 * 2.0 + 0.2 * 5.0 + 0.2 * 1.0)).abs() < 1e-6,
            "{f:?}"
        );
        assert_eq!(&f[2..], &[3.0, 4.0], "unseen cells changed: {f:?}");
        let c = values(out.coverage.clone());
        assert_eq!(c, vec![1.0, 0.5, 0.0, 0.0]);
        // Coverage accumulates and saturates at 1.
        let again = integ.step(
            IntegratedMap {
                features: Tensor::zeros([1, 2, 2], &device),
                coverage: out.coverage,
            },
            Tensor::zeros([1, 2, 2], &device),
            cov,
        );
        assert_eq!(values(again.coverage), vec![1.0, 1.0, 0.0, 0.0]);
    }

    #[test]
    fn the_start_wedge_covers_what_is_ahead_and_around() {
        let device = Device::flex();
        let g = MapGrid::global(DVec2::ZERO, 4.7, 32);
        let pos = g.cell_centre(16, 4);
        let w = values(start_wedge(
            &g,
            pos,
            0.0,
            43f64.to_radians(),
            8.0,
            2.0,
            &device,
        ));
        let at = |r: usize, c: usize| w[r * 32 + c];
        assert_eq!(at(16, 10), 1.0, "ahead");
        assert_eq!(at(16, 3), 1.0, "the disc around the drone");
        assert_eq!(at(16, 0), 0.0, "behind");
        assert_eq!(at(16, 14), 0.0, "beyond the radius");
        assert_eq!(at(26, 6), 0.0, "outside the wedge's angle");
    }
}
