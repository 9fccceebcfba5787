//! Visitation labels of PVN2's Stage 1 (REFERENCE.md A2): the ground-truth path rasterised as
//! a line into the map (value 1), the goal as its last cell, each smoothed by a Gaussian of
//! about a third of a cell and normalised to sum 1. The label is then multiplied by the
//! accumulated coverage, and the mass removed becomes the "outside the observed region"
//! outcome, so a label is a distribution over the cells plus one.

use aviary_proto::Point2;
use aviary_sim::math::DVec2;

use crate::ground_map::grid::MapGrid;

/// A distribution over a grid's cells plus the "outside the observed region" outcome.
#[derive(Debug, Clone, PartialEq)]
pub struct VisitationLabel {
    /// Probability of each cell, row-major.
    pub cells: Vec<f32>,
    /// Probability of the outside outcome.
    pub outside: f32,
}

impl VisitationLabel {
    /// Total probability (1 up to rounding).
    pub fn total(&self) -> f32 {
        self.cells.iter().sum::<f32>() + self.outside
    }
}

/// Smoothing of the labels, in cells (drif: about a third of a cell).
pub const SMOOTHING_CELLS: f64 = 1.0 / 3.0;

/// The cells a polyline passes through, marked 1 (sampled every quarter cell).
pub fn rasterise_path(grid: &MapGrid, path: &[Point2]) -> Vec<f32> {
    let mut m = vec![0.0f32; grid.len()];
    let mut mark = |p: DVec2| {
        if let Some((r, c)) = grid.cell_of(p) {
            m[r * grid.cells + c] = 1.0;
        }
    };
    let pts: Vec<DVec2> = path.iter().map(|p| DVec2::new(p[0], p[1])).collect();
    if let Some(first) = pts.first() {
        mark(*first);
    }
    for w in pts.windows(2) {
        let (a, b) = (w[0], w[1]);
        let steps = ((b - a).length() / (grid.cell_m / 4.0)).ceil().max(1.0) as usize;
        for k in 1..=steps {
            mark(a + (b - a) * (k as f64 / steps as f64));
        }
    }
    m
}

/// `m` (row-major, `n x n`) convolved with a normalised Gaussian of `sigma` cells.
pub fn smooth(m: &[f32], n: usize, sigma: f64) -> Vec<f32> {
    let radius = (3.0 * sigma).ceil().max(1.0) as isize;
    let kernel: Vec<f64> = (-radius..=radius)
        .map(|d| (-((d * d) as f64) / (2.0 * sigma * sigma)).exp())
        .collect();
    let ksum: f64 = kernel.iter().sum();
    let blur = |src: &[f32], horizontal: bool| -> Vec<f32> {
        let mut out = vec![0.0f32; n * n];
        for r in 0..n {
            for c in 0..n {
                let mut acc = 0.0f64;
                for (i, k) in kernel.iter().enumerate() {
                    let d = i as isize - radius;
                    let (rr, cc) = if horizontal {
                        (r as isize, c as isize + d)
                    } else {
                        (r as isize + d, c as isize)
                    };
                    if rr >= 0 && cc >= 0 && (rr as usize) < n && (cc as usize) < n {
                        acc += k * f64::from(src[rr as usize * n + cc as usize]);
                    }
                }
                out[r * n + c] = (acc / ksum) as f32;
            }
        }
        out
    };
    blur(&blur(m, true), false)
}

/// The label of a raw (unsmoothed) indicator map `raw` of `grid`, masked by `coverage`.
fn label_of(grid: &MapGrid, raw: &[f32], coverage: &[f32]) -> VisitationLabel {
    let s = smooth(raw, grid.cells, SMOOTHING_CELLS);
    let total: f64 = s.iter().map(|v| f64::from(*v)).sum();
    if total <= 0.0 {
        // Nothing of the path is on the grid: all mass is outside.
        return VisitationLabel {
            cells: vec![0.0; grid.len()],
            outside: 1.0,
        };
    }
    let cells: Vec<f32> = s
        .iter()
        .zip(coverage)
        .map(|(v, c)| (f64::from(*v) / total * f64::from(c.clamp(0.0, 1.0))) as f32)
        .collect();
    let kept: f32 = cells.iter().sum();
    VisitationLabel {
        cells,
        outside: (1.0 - kept).max(0.0),
    }
}

/// The trajectory-visitation label of a ground-truth `path` (world metres) on `grid`, masked
/// by the accumulated `coverage` (row-major, one value per cell).
pub fn trajectory_label(grid: &MapGrid, path: &[Point2], coverage: &[f32]) -> VisitationLabel {
    label_of(grid, &rasterise_path(grid, path), coverage)
}

/// The goal-visitation label: the path's last point.
pub fn goal_label(grid: &MapGrid, path: &[Point2], coverage: &[f32]) -> VisitationLabel {
    let mut raw = vec![0.0f32; grid.len()];
    if let Some(last) = path.last()
        && let Some((r, c)) = grid.cell_of(DVec2::new(last[0], last[1]))
    {
        raw[r * grid.cells + c] = 1.0;
    }
    label_of(grid, &raw, coverage)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid() -> MapGrid {
        MapGrid::global(DVec2::ZERO, 4.7, 32)
    }

    #[test]
    fn labels_sum_to_one_and_the_outside_mass_is_the_unobserved_share() {
        let g = grid();
        let y = g.cell_centre(16, 0).y;
        let path = [[g.cell_centre(16, 6).x, y], [g.cell_centre(16, 25).x, y]];
        // The drone has seen the left half of the map.
        let coverage: Vec<f32> = (0..g.len())
            .map(|i| if i % 32 < 16 { 1.0 } else { 0.0 })
            .collect();
        let label = trajectory_label(&g, &path, &coverage);
        assert!((label.total() - 1.0).abs() < 1e-5, "{}", label.total());
        // Exactly the smoothed path's mass on unobserved cells.
        let full = trajectory_label(&g, &path, &vec![1.0; g.len()]);
        assert!(full.outside.abs() < 1e-5);
        let unobserved: f32 = full
            .cells
            .iter()
            .zip(&coverage)
            .filter(|(_, c)| **c == 0.0)
            .map(|(v, _)| v)
            .sum();
        assert!(
            (label.outside - unobserved).abs() < 1e-5,
            "{} vs {unobserved}",
            label.outside
        );
        // 10 of the 20 path cells are unobserved.
        assert!((label.outside - 0.5).abs() < 0.03, "{}", label.outside);
    }

    #[test]
    fn the_goal_label_peaks_at_the_last_cell() {
        let g = grid();
        let a = g.cell_centre(5, 5);
        let b = g.cell_centre(20, 9);
        let label = goal_label(&g, &[[a.x, a.y], [b.x, b.y]], &vec![1.0; g.len()]);
        let best = label
            .cells
            .iter()
            .enumerate()
            .max_by(|x, y| x.1.total_cmp(y.1))
            .map(|(i, _)| i);
        assert_eq!(best, Some(20 * 32 + 9));
        assert!((label.total() - 1.0).abs() < 1e-5);
        // A third of a cell's smoothing keeps most of the mass in the goal cell.
        assert!(
            label.cells[20 * 32 + 9] > 0.8,
            "{}",
            label.cells[20 * 32 + 9]
        );
    }

    #[test]
    fn a_path_off_the_map_is_all_outside() {
        let g = grid();
        let label = trajectory_label(&g, &[[-5.0, -5.0], [-6.0, -5.0]], &vec![1.0; g.len()]);
        assert_eq!(label.outside, 1.0);
        assert!(label.cells.iter().all(|v| *v == 0.0));
    }
}
