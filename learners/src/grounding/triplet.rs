//! drif's triplet loss for the crop (and phrase) embeddings (REFERENCE.md A2): distances are
//! mean squared differences over the embedding's components; each anchor's positive
//! distance is the smallest to another exemplar of its object and its negative distance the
//! smallest to an exemplar of any other object (hard negatives), and the loss is
//!
//! `relu(d_pos - 2) + relu(2 - d_neg) + relu(d_pos - d_neg + 1)`
//!
//! averaged over the anchors that have both a positive and a negative.

use burn::tensor::{Tensor, TensorData};

/// Margin below which positives are pulled no closer.
pub const POSITIVE_RADIUS: f32 = 2.0;
/// Distance beyond which negatives are pushed no further.
pub const NEGATIVE_RADIUS: f32 = 2.0;
/// Required gap between the hardest negative and the hardest positive.
pub const MARGIN: f32 = 1.0;

/// Mean squared difference of two embeddings.
fn msd(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().max(1) as f32;
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f32>() / n
}

/// One anchor's loss from its hardest positive and negative distances.
pub fn anchor_loss(d_pos: f32, d_neg: f32) -> f32 {
    (d_pos - POSITIVE_RADIUS).max(0.0)
        + (NEGATIVE_RADIUS - d_neg).max(0.0)
        + (d_pos - d_neg + MARGIN).max(0.0)
}

/// The loss on plain vectors (the reference the tensor version is tested against; also
/// what evaluation reports). `None` when no anchor has both a positive and a negative.
pub fn triplet_loss_reference(embeddings: &[Vec<f32>], labels: &[usize]) -> Option<f32> {
    let mut total = 0.0;
    let mut n = 0usize;
    for (i, a) in embeddings.iter().enumerate() {
        let mut d_pos = f32::INFINITY;
        let mut d_neg = f32::INFINITY;
        for (j, b) in embeddings.iter().enumerate() {
            if i == j {
                continue;
            }
            let d = msd(a, b);
            if labels[j] == labels[i] {
                d_pos = d_pos.min(d);
            } else {
                d_neg = d_neg.min(d);
            }
        }
        if d_pos.is_finite() && d_neg.is_finite() {
            total += anchor_loss(d_pos, d_neg);
            n += 1;
        }
    }
    (n > 0).then(|| total / n as f32)
}

/// The loss of a batch `[n, d]` of embeddings whose rows belong to objects `labels`
/// (differentiable; the masks are built on the host). `None` when no row has both a
/// positive and a negative in the batch.
pub fn triplet_loss(embeddings: Tensor<2>, labels: &[usize]) -> Option<Tensor<1>> {
    let [n, d] = embeddings.dims();
    let device = embeddings.device();
    // Mean squared distances from |a|^2 + |b|^2 - 2 a.b, divided by d; clamped at 0
    // against rounding.
    let sq = embeddings.clone().powi_scalar(2).sum_dim(1); // [n, 1]
    let gram = embeddings.clone().matmul(embeddings.transpose()); // [n, n]
    let dist = (sq.clone() + sq.transpose() - gram.mul_scalar(2.0))
        .clamp_min(0.0)
        .div_scalar(d.max(1) as f32);
    // Entries a row may not pick get a large distance added, so a min over the row picks
    // among the allowed ones only.
    const FAR: f32 = 1e6;
    let mut pos_block = vec![FAR; n * n];
    let mut neg_block = vec![FAR; n * n];
    let mut valid = vec![0.0f32; n];
    for i in 0..n {
        let (mut has_pos, mut has_neg) = (false, false);
        for j in 0..n {
            if i == j {
                continue;
            }
            if labels[i] == labels[j] {
                pos_block[i * n + j] = 0.0;
                has_pos = true;
            } else {
                neg_block[i * n + j] = 0.0;
                has_neg = true;
            }
        }
        valid[i] = if has_pos && has_neg { 1.0 } else { 0.0 };
    }
    let count: f32 = valid.iter().sum();
    if count == 0.0 {
        return None;
    }
    let block = |v: Vec<f32>| Tensor::<2>::from_data(TensorData::new(v, [n, n]), &device);
    let d_pos = (dist.clone() + block(pos_block)).min_dim(1); // [n, 1]
    let d_neg = (dist + block(neg_block)).min_dim(1);
    let per_anchor = d_pos.clone().sub_scalar(POSITIVE_RADIUS).clamp_min(0.0)
        + d_neg
            .clone()
            .neg()
            .add_scalar(NEGATIVE_RADIUS)
            .clamp_min(0.0)
        + (d_pos - d_neg).add_scalar(MARGIN).clamp_min(0.0);
    let mask = Tensor::<2>::from_data(TensorData::new(valid, [n, 1]), &device);
    Some((per_anchor * mask).sum().div_scalar(count))
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Device;

    #[test]
    fn a_hand_computed_batch() {
        // 1-D embeddings (mean squared distance = squared difference): object 0 at 0 and 1,
        // object 1 at 4.
        let e = vec![vec![0.0], vec![1.0], vec![4.0]];
        let labels = [0, 0, 1];
        // Anchor 0: d_pos 1, d_neg 16 -> 0 + 0 + relu(1 - 16 + 1) = 0.
        // Anchor 1: d_pos 1, d_neg 9 -> 0.
        // Anchor 2 has no positive: left out. So the loss is 0.
        assert_eq!(triplet_loss_reference(&e, &labels), Some(0.0));
        // Object 1 moved to 1.5: anchor 0: d_pos 1, d_neg 2.25 -> relu(1 - 2.25 + 1) = 0;
        // anchor 1: d_pos 1, d_neg 0.25 -> relu(2 - 0.25) + relu(1 - 0.25 + 1) = 1.75 + 1.75.
        let e2 = vec![vec![0.0], vec![1.0], vec![1.5]];
        let want = (0.0 + 3.5) / 2.0;
        let got = triplet_loss_reference(&e2, &labels).expect("anchors");
        assert!((got - want).abs() < 1e-6, "{got}");
        // One object only: no negatives anywhere.
        assert_eq!(triplet_loss_reference(&e2, &[0, 0, 0]), None);
        assert_eq!(anchor_loss(3.0, 0.0), 1.0 + 2.0 + 4.0);
    }

    #[test]
    fn the_tensor_loss_equals_the_reference() {
        let device = Device::flex();
        let rows: Vec<Vec<f32>> = (0..6)
            .map(|i| {
                (0..4)
                    .map(|k| ((i * 7 + k * 3) % 5) as f32 * 0.6 - 1.0)
                    .collect()
            })
            .collect();
        let labels = [0, 0, 1, 1, 2, 2];
        let want = triplet_loss_reference(&rows, &labels).expect("anchors");
        let flat: Vec<f32> = rows.iter().flatten().copied().collect();
        let t = Tensor::<2>::from_data(TensorData::new(flat, [6, 4]), &device);
        let got: f32 = triplet_loss(t, &labels).expect("anchors").into_scalar();
        assert!((got - want).abs() < 1e-4, "{got} vs {want}");
    }
}
