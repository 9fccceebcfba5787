//! Visitation distributions over map cells plus the "outside" outcome, and their loss: the
//! soft cross-entropy of PVN2's Stage 1 (REFERENCE.md A2) against [`VisitationLabel`]s.

use burn::tensor::activation::log_softmax;
use burn::tensor::{Device, Tensor, TensorData};

use aviary_sim::math::DVec2;
use aviary_sim::metrics::earth_movers_distance;

use super::labels::VisitationLabel;
use crate::ground_map::grid::MapGrid;

/// Labels as a `[b, cells + 1]` target (the outside probability last).
pub fn label_batch(labels: &[&VisitationLabel], device: &Device) -> Tensor<2> {
    let k = labels.first().map_or(1, |l| l.cells.len() + 1);
    let mut data = Vec::with_capacity(labels.len() * k);
    for l in labels {
        data.extend_from_slice(&l.cells);
        data.push(l.outside);
    }
    Tensor::from_data(TensorData::new(data, [labels.len(), k]), device)
}

/// Mean over the batch of `-sum_i target_i log softmax(logits)_i`, nats.
pub fn soft_cross_entropy(logits: Tensor<2>, target: Tensor<2>) -> Tensor<1> {
    let b = logits.dims()[0].max(1);
    (log_softmax(logits, 1) * target)
        .sum()
        .neg()
        .div_scalar(b as f32)
}

/// Equal-weight points standing for a distribution over `grid`'s cells (`probs`, the
/// in-map part): `n` points at the cell centres where the cumulative mass crosses
/// `(k + 0.5) / n` (systematic resampling), so the point cloud's histogram approximates the
/// distribution to within `1 / n` per cell. Empty when the map holds no mass.
pub fn quantile_points(grid: &MapGrid, probs: &[f32], n: usize) -> Vec<DVec2> {
    let total: f64 = probs.iter().map(|&p| f64::from(p.max(0.0))).sum();
    if total <= 1e-12 || n == 0 {
        return Vec::new();
    }
    let mut out = Vec::with_capacity(n);
    let mut acc = 0.0;
    let mut k = 0;
    for (i, &p) in probs.iter().enumerate() {
        acc += f64::from(p.max(0.0)) / total;
        while k < n && (k as f64 + 0.5) / n as f64 <= acc {
            out.push(grid.cell_centre(i / grid.cells, i % grid.cells));
            k += 1;
        }
    }
    // Rounding can leave the last quantiles unplaced: they belong to the last massive cell.
    if let Some(last) = probs.iter().rposition(|&p| p > 0.0) {
        while out.len() < n {
            out.push(grid.cell_centre(last / grid.cells, last % grid.cells));
        }
    }
    out
}

/// Earth mover's distance, metres, between two distributions over `grid`'s cells (each
/// renormalised over the map; the outside outcome is not part of it), through `n` quantile
/// points each. `None` when either holds no mass on the map.
pub fn visitation_emd_m(grid: &MapGrid, p: &[f32], q: &[f32], n: usize) -> Option<f64> {
    let (a, b) = (quantile_points(grid, p, n), quantile_points(grid, q, n));
    (!a.is_empty() && !b.is_empty()).then(|| earth_movers_distance(&a, &b))
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_emd_of_a_shifted_blob_is_the_shift() {
        use super::*;
        let grid = MapGrid::global(DVec2::ZERO, 4.0, 16);
        let mut p = vec![0.0f32; 256];
        let mut q = vec![0.0f32; 256];
        // Two cells of equal mass; q is p moved 3 cells (0.75 m) along +x.
        for (r, c) in [(4, 2), (5, 2)] {
            p[r * 16 + c] = 0.5;
            q[r * 16 + c + 3] = 0.5;
        }
        let d = visitation_emd_m(&grid, &p, &q, 32).unwrap_or(f64::NAN);
        assert!((d - 0.75).abs() < 1e-9, "{d}");
        assert_eq!(visitation_emd_m(&grid, &p, &p, 32), Some(0.0));
        assert_eq!(visitation_emd_m(&grid, &p, &[0.0; 256], 32), None);
    }

    use super::*;

    #[test]
    fn the_loss_of_a_uniform_prediction_is_the_log_of_the_outcomes() {
        let device = Device::flex();
        let label = VisitationLabel {
            cells: vec![0.25, 0.25, 0.0, 0.25],
            outside: 0.25,
        };
        let t = label_batch(&[&label], &device);
        let loss: f32 = soft_cross_entropy(Tensor::zeros([1, 5], &device), t.clone()).into_scalar();
        assert!((f64::from(loss) - 5f64.ln()).abs() < 1e-5, "{loss}");
        // Putting the mass where the label is lowers it.
        let good = Tensor::<2>::from_data(
            TensorData::new(vec![2.0f32, 2.0, -5.0, 2.0, 2.0], [1, 5]),
            &device,
        );
        assert!(soft_cross_entropy(good, t).into_scalar::<f32>() < loss);
    }
}
