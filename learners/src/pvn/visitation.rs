//! Visitation distributions over map cells plus the "outside" outcome, and their loss: the
//! soft cross-entropy of PVN2's Stage 1 (REFERENCE.md A2) against [`VisitationLabel`]s.

use burn::tensor::activation::log_softmax;
use burn::tensor::{Device, Tensor, TensorData};

use super::labels::VisitationLabel;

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

#[cfg(test)]
mod tests {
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
