//! Losses: the thesis's per-(waypoint, axis) cross-entropy over binned logits, and binary
//! cross-entropy (plus Dice) for masks.

use burn::tensor::activation::log_softmax;
use burn::tensor::{Int, Tensor};

use crate::bins::{AXES, BINS, WAYPOINTS};

/// Mean cross-entropy over the 18 (waypoint, axis) classifications: `logits` `[B, 1800]`,
/// `labels` `[B, 18]` bin indices.
pub fn binned_cross_entropy(logits: Tensor<2>, labels: Tensor<2, Int>) -> Tensor<1> {
    let [b, _] = logits.dims();
    let groups = WAYPOINTS * AXES;
    let logp = log_softmax(logits.reshape([b, groups, BINS]), 2);
    let picked = logp.gather(2, labels.reshape([b, groups, 1]));
    picked.mean().neg()
}

/// Mean binary cross-entropy of mask logits against 0/1 targets, computed stably:
/// `max(x, 0) - x t + log(1 + exp(-|x|))`.
pub fn bce_with_logits(logits: Tensor<4>, targets: Tensor<4>) -> Tensor<1> {
    let relu = logits.clone().clamp_min(0.0);
    let softplus = logits.clone().abs().neg().exp().log1p();
    (relu - logits * targets + softplus).mean()
}

/// Soft Dice loss `1 - 2 |P T| / (|P| + |T|)` of mask logits against 0/1 targets.
pub fn dice_loss(logits: Tensor<4>, targets: Tensor<4>) -> Tensor<1> {
    let p = burn::tensor::activation::sigmoid(logits);
    let inter = (p.clone() * targets.clone()).sum();
    let total = p.sum() + targets.sum();
    (inter.mul_scalar(2.0).add_scalar(1.0) / total.add_scalar(1.0))
        .neg()
        .add_scalar(1.0)
}
