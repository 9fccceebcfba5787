//! Leaky ReLU (ReLU at slope 0) and its gradient, in place and spread over the rayon pool.
//!
//! burn computes a leaky ReLU as a masked select and its gradient as two more, on one thread:
//! in LingUNet's training step that was a third of the time the main thread worked while the
//! pool's threads waited.

use rayon::prelude::*;

/// Elements per parallel task: large enough that scheduling is negligible, small enough that
/// a 16-image activation map splits over both cores.
const CHUNK: usize = 1 << 14;

/// `x = max(x, slope * x)` for `0 <= slope <= 1`, in place.
pub fn leaky_relu_in_place(x: &mut [f32], slope: f32) {
    x.par_chunks_mut(CHUNK).for_each(|c| {
        for v in c {
            if *v < 0.0 {
                *v *= slope;
            }
        }
    });
}

/// The input gradient from the output `y` of [`leaky_relu_in_place`] and the output gradient
/// `grad` (overwritten): `grad * (y > 0 ? 1 : slope)`. With a positive slope `y` has the
/// input's sign; at slope 0 `y > 0` exactly where the input was.
pub fn leaky_relu_backward_in_place(y: &[f32], grad: &mut [f32], slope: f32) {
    assert_eq!(y.len(), grad.len(), "output and gradient sizes");
    grad.par_chunks_mut(CHUNK)
        .zip(y.par_chunks(CHUNK))
        .for_each(|(g, y)| {
            for (g, y) in g.iter_mut().zip(y) {
                if *y <= 0.0 {
                    *g *= slope;
                }
            }
        });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_the_definition_and_its_derivative() {
        let x: Vec<f32> = (0..40_000).map(|i| ((i as f32) * 0.37).sin()).collect();
        for slope in [0.0f32, 0.01, 0.2] {
            let mut y = x.clone();
            leaky_relu_in_place(&mut y, slope);
            let mut g: Vec<f32> = (0..x.len()).map(|i| 1.0 + i as f32 * 1e-4).collect();
            let g0 = g.clone();
            leaky_relu_backward_in_place(&y, &mut g, slope);
            for i in 0..x.len() {
                let want = if x[i] > 0.0 { x[i] } else { slope * x[i] };
                assert_eq!(y[i], want);
                let d = if x[i] > 0.0 { 1.0 } else { slope };
                assert_eq!(g[i], g0[i] * d);
            }
        }
    }
}
