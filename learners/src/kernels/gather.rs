//! Weighted gathers along a row: `out[c, i] = sum_k weights[k, i] * source[c, taps[k, i]]`
//! (bilinear sampling of feature maps at fixed points, PVN2's projection and egocentric
//! resampling) and the scatter-add that is its gradient, one channel per parallel task.
//!
//! burn's version was four index-selects, four products and three sums forward and as many
//! single-threaded scatter-adds backward, twice per frame of a Stage 1 step.

use rayon::prelude::*;

/// `out[c, i] = sum_k weights[k][i] * source[c, taps[k][i]]` for `source` `[channels, m]`;
/// `out` is `[channels, n]`.
///
/// # Panics
/// If the tap and weight rows differ in length or a tap is outside `0..m`.
pub fn forward(source: &[f32], m: usize, taps: &[Vec<usize>], weights: &[Vec<f32>]) -> Vec<f32> {
    let n = check(m, taps, weights);
    let channels = source.len().checked_div(m).unwrap_or(0);
    let mut out = super::zeroed(channels * n);
    if n == 0 || m == 0 {
        return out;
    }
    out.par_chunks_mut(n)
        .zip(source.par_chunks(m))
        .with_min_len(super::min_items(4 * n))
        .for_each(|(o, src)| {
            for (t, w) in taps.iter().zip(weights) {
                for ((o, t), w) in o.iter_mut().zip(t).zip(w) {
                    *o += w * src[*t];
                }
            }
        });
    out
}

/// The gradient with respect to `source` (`[channels, m]`) from `grad` (`[channels, n]`).
pub fn backward(grad: &[f32], m: usize, taps: &[Vec<usize>], weights: &[Vec<f32>]) -> Vec<f32> {
    let n = check(m, taps, weights);
    let channels = grad.len().checked_div(n).unwrap_or(0);
    let mut ds = super::zeroed(channels * m);
    if n == 0 || m == 0 {
        return ds;
    }
    ds.par_chunks_mut(m)
        .zip(grad.par_chunks(n))
        .with_min_len(super::min_items(4 * n))
        .for_each(|(d, g)| {
            for (t, w) in taps.iter().zip(weights) {
                for ((g, t), w) in g.iter().zip(t).zip(w) {
                    d[*t] += w * g;
                }
            }
        });
    ds
}

/// Points per row; panics on malformed taps (a caller bug, as the sampler builds them).
fn check(m: usize, taps: &[Vec<usize>], weights: &[Vec<f32>]) -> usize {
    assert_eq!(taps.len(), weights.len(), "one weight row per tap row");
    let n = taps.first().map_or(0, Vec::len);
    for (t, w) in taps.iter().zip(weights) {
        assert!(t.len() == n && w.len() == n, "tap rows of one length");
        assert!(t.iter().all(|t| *t < m), "tap outside the source row");
    }
    n
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `<gather(s), g> = <s, scatter(g)>`: the backward pass is the adjoint.
    #[test]
    fn backward_is_the_adjoint_of_forward() {
        let (m, n, c) = (7, 5, 3);
        let taps = vec![vec![0, 3, 6, 3, 1], vec![2, 2, 5, 0, 6]];
        let weights = vec![
            vec![0.5, 0.25, 1.0, 0.0, 0.3],
            vec![0.5, 0.75, 0.0, 1.0, 0.7],
        ];
        let s: Vec<f32> = (0..c * m).map(|i| (i as f32 * 0.7).sin()).collect();
        let g: Vec<f32> = (0..c * n).map(|i| (i as f32 * 1.3).cos()).collect();
        let y = forward(&s, m, &taps, &weights);
        assert!((y[1] - (0.25 * s[3] + 0.75 * s[2])).abs() < 1e-6);
        let ds = backward(&g, m, &taps, &weights);
        let lhs: f32 = y.iter().zip(&g).map(|(a, b)| a * b).sum();
        let rhs: f32 = s.iter().zip(&ds).map(|(a, b)| a * b).sum();
        assert!((lhs - rhs).abs() < 1e-5, "{lhs} vs {rhs}");
    }
}
