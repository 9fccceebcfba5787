//! CPU kernels for the hot operations of aviary's networks, on plain `f32` slices.
//!
//! burn's `flex` backend computes convolution gradients generically: the input gradient as a
//! transposed convolution and the weight gradient as a convolution whose kernel is the whole
//! output image, each with fresh buffers and single-threaded re-layouts. These kernels do the
//! textbook thing instead: stride-1 3x3 layers by direct convolution from a padded copy of
//! each image (`direct_conv`), the rest by im2col into per-thread buffers that are reused
//! across calls and one matrix product per image through the `gemm` crate; images spread over
//! the rayon pool, and weight gradients reduced from per-image partial sums in image order.
//! [`crate::ops`] plugs them into burn as a backend extension with its own backward pass.

pub mod activation;
pub mod batch_norm;
pub mod conv;
mod conv_geometry;
mod direct_conv;
pub mod gather;
mod gemm;
mod grouped_weight_grad;
mod im2col;
pub mod instance_norm;
pub mod pool;
pub mod simd_level;

/// A zeroed vector of `len` floats, zeroed by the rayon pool: kernel outputs are allocated on
/// the calling thread, and `vec![0.0; len]` clearing (reused) multi-megabyte blocks there was
/// a third of the main thread's time in U-Net training while the pool's threads waited.
pub(crate) fn zeroed(len: usize) -> Vec<f32> {
    use rayon::prelude::*;
    // Below ~1 MB waking the pool costs more than clearing (batch-1 inference got slower).
    if len < PARALLEL_MIN {
        return vec![0f32; len];
    }
    let mut v = Vec::with_capacity(len);
    v.par_extend(rayon::iter::repeat_n(0f32, len));
    v
}

/// Elements below which a kernel's element-wise pass stays on one thread: waking the pool for
/// a small tensor costs more than it saves (batch-1 inference measured slower split).
pub(crate) const PARALLEL_MIN: usize = 1 << 18;

/// The least number of `unit`-element items per parallel task so a task has at least
/// [`PARALLEL_MIN`] / 16 elements (and tiny tensors run as one task).
pub(crate) fn min_items(unit: usize) -> usize {
    ((PARALLEL_MIN / 16) / unit.max(1)).max(1)
}
