//! Alignment of region proposals with instruction references through the object database
//! (REFERENCE.md A, "Few-shot object grounding"):
//!
//! `Align(b, r) = sum_o P(o|b) P(b) P(o|r) / P(o)`
//!
//! `P(o|b)` and `P(o|r)` are kernel density estimates over the database's image and phrase
//! embeddings ([`KernelDensity`]); `P(b)` is a box's objectness normalised over the boxes;
//! `P(o)` is uniform. Because the database enters only through the exemplars, adding an
//! object changes alignment without touching a model.

use aviary_proto::FieldError;

/// drif's kernel variance for image embeddings.
pub const IMAGE_VARIANCE: f32 = 2.0;
/// drif's kernel variance for phrase embeddings.
pub const PHRASE_VARIANCE: f32 = 0.5;

/// Per-object isotropic Gaussian kernels over exemplar embeddings: an object's density at
/// `e` is `sum_k exp(-|e - x_k|^2 / (2 variance))` over its exemplars `x_k` (unnormalised,
/// as drif's are), and the posterior over objects normalises those densities.
#[derive(Debug, Clone, PartialEq)]
pub struct KernelDensity {
    variance: f32,
    dim: usize,
    /// Per object, its exemplars' embeddings.
    objects: Vec<Vec<Vec<f32>>>,
}

impl KernelDensity {
    /// Kernels of `variance` over `objects` (per object, at least one exemplar; every
    /// embedding of one length).
    pub fn new(variance: f32, objects: Vec<Vec<Vec<f32>>>) -> Result<Self, FieldError> {
        if !(variance.is_finite() && variance > 0.0) {
            return Err(FieldError::new(
                "variance",
                format!("must be positive, got {variance}"),
            ));
        }
        let dim = objects
            .first()
            .and_then(|o| o.first())
            .map(Vec::len)
            .ok_or_else(|| FieldError::new("objects", "need at least one object exemplar"))?;
        for (i, o) in objects.iter().enumerate() {
            if o.is_empty() {
                return Err(FieldError::new(format!("objects[{i}]"), "has no exemplars"));
            }
            if o.iter()
                .any(|x| x.len() != dim || x.iter().any(|v| !v.is_finite()))
            {
                return Err(FieldError::new(
                    format!("objects[{i}]"),
                    format!("every exemplar must be {dim} finite numbers"),
                ));
            }
        }
        Ok(Self {
            variance,
            dim,
            objects,
        })
    }

    /// Number of objects.
    pub fn len(&self) -> usize {
        self.objects.len()
    }

    /// Whether there are no objects (never, once built).
    pub fn is_empty(&self) -> bool {
        self.objects.is_empty()
    }

    /// Embedding length.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Log of each object's density at `e` (log-sum-exp over its exemplars, so far-away
    /// queries do not underflow to 0 / 0).
    pub fn log_densities(&self, e: &[f32]) -> Vec<f32> {
        let k = -0.5 / self.variance;
        self.objects
            .iter()
            .map(|exemplars| {
                let logs: Vec<f32> = exemplars
                    .iter()
                    .map(|x| k * squared_distance(e, x))
                    .collect();
                log_sum_exp(&logs)
            })
            .collect()
    }

    /// `P(o | e)` for every object: the densities normalised over objects.
    pub fn posterior(&self, e: &[f32]) -> Vec<f32> {
        softmax(&self.log_densities(e))
    }
}

/// Squared Euclidean distance (over the shorter length if they differ).
pub fn squared_distance(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

fn log_sum_exp(v: &[f32]) -> f32 {
    let m = v.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    if !m.is_finite() {
        return m;
    }
    m + v.iter().map(|x| (x - m).exp()).sum::<f32>().ln()
}

fn softmax(logs: &[f32]) -> Vec<f32> {
    let m = logs.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let e: Vec<f32> = logs.iter().map(|x| (x - m).exp()).collect();
    let z: f32 = e.iter().sum();
    e.into_iter().map(|x| x / z).collect()
}

/// `Align(b, r)` for every box: `box_posteriors[b]` is `P(o|b)` over the objects,
/// `objectness[b]` the proposal's score (normalised over boxes here to give `P(b)`), and
/// `reference_posterior` is `P(o|r)`. With `P(o) = 1/N` uniform the sum is
/// `N P(b) sum_o P(o|b) P(o|r)`.
pub fn align(
    box_posteriors: &[Vec<f32>],
    objectness: &[f32],
    reference_posterior: &[f32],
) -> Vec<f32> {
    let total: f32 = objectness.iter().map(|p| p.max(0.0)).sum();
    let n = reference_posterior.len() as f32;
    box_posteriors
        .iter()
        .zip(objectness)
        .map(|(pb, &s)| {
            let p_b = if total > 0.0 { s.max(0.0) / total } else { 0.0 };
            let agree: f32 = pb.iter().zip(reference_posterior).map(|(a, b)| a * b).sum();
            n * p_b * agree
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_posterior_matches_a_hand_computed_case() {
        // Two objects in 1-D: A has exemplars at 0 and 2, B one at 4; variance 2 (k = -1/4).
        let kde = KernelDensity::new(2.0, vec![vec![vec![0.0], vec![2.0]], vec![vec![4.0]]])
            .expect("valid");
        // At e = 1: A = exp(-1/4) + exp(-1/4), B = exp(-9/4).
        let a = 2.0 * (-0.25f32).exp();
        let b = (-2.25f32).exp();
        let p = kde.posterior(&[1.0]);
        assert!((p[0] - a / (a + b)).abs() < 1e-6, "{p:?}");
        assert!((p[1] - b / (a + b)).abs() < 1e-6);
        // Far away it still normalises (log-sum-exp): nearer to B wins.
        let far = kde.posterior(&[1000.0]);
        assert!(
            far[1] > 0.999 && (far[0] + far[1] - 1.0).abs() < 1e-6,
            "{far:?}"
        );
        assert!(KernelDensity::new(0.0, vec![vec![vec![0.0]]]).is_err());
        assert!(KernelDensity::new(1.0, vec![vec![vec![0.0]], vec![]]).is_err());
        assert!(KernelDensity::new(1.0, vec![vec![vec![0.0]], vec![vec![1.0, 2.0]]]).is_err());
    }

    #[test]
    fn alignment_matches_a_hand_computed_case() {
        // Two boxes, two objects. Box 0 looks like object 0 (0.9/0.1), box 1 like object 1
        // (0.2/0.8); objectness 3 and 1, so P(b) = 0.75 and 0.25. The reference names
        // object 1 (0.1/0.9).
        let boxes = vec![vec![0.9, 0.1], vec![0.2, 0.8]];
        let r = [0.1, 0.9];
        let a = align(&boxes, &[3.0, 1.0], &r);
        // Box 0: 2 * 0.75 * (0.09 + 0.09) = 0.27; box 1: 2 * 0.25 * (0.02 + 0.72) = 0.37.
        assert!((a[0] - 0.27).abs() < 1e-6, "{a:?}");
        assert!((a[1] - 0.37).abs() < 1e-6, "{a:?}");
        // With no objectness at all nothing aligns.
        assert_eq!(align(&boxes, &[0.0, 0.0], &r), vec![0.0, 0.0]);
    }

    #[test]
    fn adding_an_object_moves_alignment_to_it() {
        // A query embedding at 5 aligns weakly with the two objects near 0; once an object
        // with exemplars around 5 is in the database, almost all of P(o|b) goes to it.
        let mut objects = vec![vec![vec![0.0], vec![0.5]], vec![vec![-1.0]]];
        let before = KernelDensity::new(IMAGE_VARIANCE, objects.clone()).expect("valid");
        objects.push(vec![vec![4.8], vec![5.1], vec![5.3]]);
        let after = KernelDensity::new(IMAGE_VARIANCE, objects).expect("valid");
        assert_eq!(before.len(), 2);
        let p = after.posterior(&[5.0]);
        assert!(p[2] > 0.99, "{p:?}");
    }
}
