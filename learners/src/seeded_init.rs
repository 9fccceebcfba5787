//! Fresh weights that are the same on every run of a seed. burn initialises parameters
//! lazily, on first use, drawing from the backend's one global RNG at that moment: saving a
//! fresh model (which serialises tensors in parallel) or another thread drawing in between
//! would make the weights depend on scheduling. [`seeded`] seeds, builds and materialises
//! every parameter in module order under one process-wide lock, and [`random`] draws a
//! tensor under the same lock: a draw anywhere else (an unseeded `init` used unloaded, a bare
//! `Tensor::random`) could land between another thread's seeding and its parameters, so
//! every draw of aviary's code and tests goes through one of the two (a test in
//! `tests/tests/structure.rs` checks the bare draws). Loading a checkpoint into a fresh
//! module draws nothing: burn replaces a lazy parameter without initialising it.

use std::sync::Mutex;

use burn::module::{Module, ModuleVisitor, Param};
use burn::tensor::{Device, Distribution, Shape, Tensor};

static INIT: Mutex<()> = Mutex::new(());

struct Touch;

impl ModuleVisitor for Touch {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let _ = param.val();
    }
}

/// The module `build` makes on `device` after seeding it with `seed`, with every parameter
/// already drawn.
pub fn seeded<M: Module>(device: &Device, seed: u64, build: impl FnOnce(&Device) -> M) -> M {
    let _guard = INIT
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    device.seed(seed);
    let model = build(device);
    model.visit(&mut Touch);
    model
}

/// A tensor of `shape` drawn from `distribution` on `device` after seeding it with `seed`,
/// the same on every run of the seed whatever other threads draw meanwhile.
pub fn random<const D: usize, S: Into<Shape>>(
    device: &Device,
    seed: u64,
    shape: S,
    distribution: Distribution,
) -> Tensor<D> {
    let _guard = INIT
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    device.seed(seed);
    Tensor::random(shape, distribution, device)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn values(m: &crate::unet::UNet) -> Vec<(String, Vec<u8>)> {
        let bytes = crate::tensors::weights_to_bytes(m).unwrap_or_default();
        let st = safetensors::SafeTensors::deserialize(&bytes);
        let Ok(st) = st else {
            return Vec::new();
        };
        let mut v: Vec<(String, Vec<u8>)> = st
            .tensors()
            .into_iter()
            .map(|(n, t)| (n, t.data().to_vec()))
            .collect();
        v.sort();
        v
    }

    #[test]
    fn two_models_of_one_seed_are_equal_even_when_saved_later() {
        let device = Device::flex().autodiff();
        let cfg = crate::unet::UNetConfig::default();
        let a = seeded(&device, 3, |d| cfg.init(d));
        let other = seeded(&device, 4, |d| cfg.init(d));
        let b = seeded(&device, 3, |d| cfg.init(d));
        let (va, vb) = (values(&a), values(&b));
        assert!(!va.is_empty());
        assert!(va == vb, "the same seed gave other weights");
        assert!(values(&other) != va, "another seed gave the same weights");
    }
}
