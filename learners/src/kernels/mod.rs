//! CPU kernels for the hot operations of aviary's networks, on plain `f32` slices.
//!
//! burn's `flex` backend computes convolution gradients generically: the input gradient as a
//! transposed convolution and the weight gradient as a convolution whose kernel is the whole
//! output image, each with fresh buffers and single-threaded re-layouts. These kernels do the
//! textbook thing instead: im2col into per-thread buffers that are reused across calls, one
//! matrix product per image through the `gemm` crate, images spread over the rayon pool, and
//! weight gradients reduced from per-thread partial sums. [`crate::ops`] plugs them into burn
//! as a backend extension with its own backward pass.

pub mod activation;
pub mod batch_norm;
pub mod conv;
pub mod gather;
mod gemm;
pub mod instance_norm;
pub mod pool;

/// A zeroed vector of `len` floats, zeroed by the rayon pool: kernel outputs are allocated on
/// the calling thread, and `vec![0.0; len]` clearing (reused) multi-megabyte blocks there was
/// a third of the main thread's time in U-Net training while the pool's threads waited.
pub(crate) fn zeroed(len: usize) -> Vec<f32> {
    use rayon::prelude::*;
    let mut v = Vec::with_capacity(len);
    v.par_extend(rayon::iter::repeat_n(0f32, len));
    v
}
