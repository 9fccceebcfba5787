//! Map grids on the ground plane (world ENU, metres). Cell `(row, col)` is row-major with
//! `col` along +x and `row` along +y of the grid's own frame; a cell's value describes the
//! square around its centre. The global grid is axis-aligned over the world; the egocentric
//! grid is centred on the drone and turned with its heading (+col = forward, +row = left).

use aviary_sim::math::{DVec2, DVec3};

/// A square grid of `cells x cells` on the ground.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapGrid {
    /// Cells along each side.
    pub cells: usize,
    /// Side of one cell, metres.
    pub cell_m: f64,
    /// World position of the grid's centre (ground plane), metres.
    pub centre: DVec2,
    /// Rotation of the grid's +col axis from world +x, radians (0 for the global grid, the
    /// drone's yaw for the egocentric one).
    pub yaw: f64,
}

impl MapGrid {
    /// The global grid over the square world `[min, min + side]^2` (drif: 32 cells over the
    /// 4.7 m arena).
    pub fn global(min: DVec2, side_m: f64, cells: usize) -> Self {
        let side = side_m.max(f64::MIN_POSITIVE);
        Self {
            cells: cells.max(1),
            cell_m: side / cells.max(1) as f64,
            centre: min + DVec2::splat(side / 2.0),
            yaw: 0.0,
        }
    }

    /// The egocentric grid at the same scale as `global`, `cells` across, centred on the drone
    /// at `position` with heading `yaw` (drif: 64 cells, twice the global extent).
    pub fn egocentric(global: &MapGrid, cells: usize, position: DVec2, yaw: f64) -> Self {
        Self {
            cells: cells.max(1),
            cell_m: global.cell_m,
            centre: position,
            yaw,
        }
    }

    /// Number of cells.
    pub fn len(&self) -> usize {
        self.cells * self.cells
    }

    /// Whether the grid has no cells (never: a grid has at least one).
    pub fn is_empty(&self) -> bool {
        self.cells == 0
    }

    /// The grid's axes in the world: (+col, +row) unit vectors.
    fn axes(&self) -> (DVec2, DVec2) {
        let (s, c) = self.yaw.sin_cos();
        (DVec2::new(c, s), DVec2::new(-s, c))
    }

    /// World position (ground plane) of the centre of cell `(row, col)`.
    pub fn cell_centre(&self, row: usize, col: usize) -> DVec2 {
        let half = self.cells as f64 / 2.0;
        let (ax, ay) = self.axes();
        let a = (col as f64 + 0.5 - half) * self.cell_m;
        let b = (row as f64 + 0.5 - half) * self.cell_m;
        self.centre + ax * a + ay * b
    }

    /// Cell centres as world points on the ground (`z = 0`), row-major.
    pub fn ground_points(&self) -> Vec<DVec3> {
        let mut v = Vec::with_capacity(self.len());
        for r in 0..self.cells {
            for c in 0..self.cells {
                let p = self.cell_centre(r, c);
                v.push(DVec3::new(p.x, p.y, 0.0));
            }
        }
        v
    }

    /// Continuous grid coordinates `(row, col)` of a world point (cell centres at `i + 0.5`).
    pub fn to_grid(&self, p: DVec2) -> DVec2 {
        let (ax, ay) = self.axes();
        let d = p - self.centre;
        let half = self.cells as f64 / 2.0;
        DVec2::new(
            d.dot(ay) / self.cell_m + half,
            d.dot(ax) / self.cell_m + half,
        )
    }

    /// The cell containing a world point, if it is on the grid.
    pub fn cell_of(&self, p: DVec2) -> Option<(usize, usize)> {
        let g = self.to_grid(p);
        let n = self.cells as f64;
        (g.x >= 0.0 && g.y >= 0.0 && g.x < n && g.y < n).then_some((g.x as usize, g.y as usize))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cells_round_trip_between_world_and_grid() {
        let g = MapGrid::global(DVec2::ZERO, 4.7, 32);
        assert!((g.cell_m - 4.7 / 32.0).abs() < 1e-12);
        let p = g.cell_centre(3, 7);
        assert!((p.x - 7.5 * g.cell_m).abs() < 1e-12 && (p.y - 3.5 * g.cell_m).abs() < 1e-12);
        assert_eq!(g.cell_of(p), Some((3, 7)));
        assert_eq!(g.cell_of(DVec2::new(-0.01, 1.0)), None);
        // The egocentric grid turns with the drone: +col is forward.
        let e = MapGrid::egocentric(&g, 64, DVec2::new(1.0, 1.0), std::f64::consts::FRAC_PI_2);
        let ahead = e.cell_centre(32, 40);
        // Half a cell to the left of the axis (row 32 of 64 is the first row left of it).
        assert!((ahead.x - (1.0 - 0.5 * g.cell_m)).abs() < 1e-9, "{ahead}");
        assert!((ahead.y - (1.0 + 8.5 * g.cell_m)).abs() < 1e-9, "{ahead}");
        assert_eq!(e.cell_of(ahead), Some((32, 40)));
    }
}
