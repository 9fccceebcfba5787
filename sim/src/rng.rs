//! Seeded random streams. Every random choice in aviary comes from a [`SimRng`] derived from
//! the episode seed, so episodes are reproducible bit for bit.

use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;

/// The generator used everywhere (ChaCha8: value-stable across platforms and releases).
pub type SimRng = ChaCha8Rng;

/// Independent streams derived from one seed: the layout, the task and the dynamics noise do
/// not shift when one of them draws more numbers.
pub fn stream(seed: u64, purpose: u64) -> SimRng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(purpose);
    rng
}

/// Stream ids.
pub mod streams {
    /// World layout.
    pub const LAYOUT: u64 = 1;
    /// Task: instruction, fruit placement, start pose.
    pub const TASK: u64 = 2;
    /// Policy-side randomness (exploration noise).
    pub const POLICY: u64 = 3;
    /// Rendering randomisation.
    pub const RENDER: u64 = 4;
    /// The procedural novel objects (their colours and sizes).
    pub const NOVEL_OBJECTS: u64 = 5;
}
