//! Cross-crate end-to-end tests live in `tests/tests/`; this library holds their shared
//! helpers.
// Test helpers: failing loudly (panicking) is their job.
#![allow(clippy::unwrap_used, clippy::expect_used)]

pub mod episode_log;
pub mod multipart;
pub mod openapi;
pub mod python;
pub mod server;
pub mod webdriver;

use aviary_proto::{EpisodeSpec, PolicySpec, WorldKind, WorldSpec};

/// A spec for the expert flying `kind` with `seed`.
pub fn expert_spec(kind: WorldKind, seed: u64) -> EpisodeSpec {
    EpisodeSpec::new(WorldSpec::preset(kind), seed, PolicySpec::Expert)
}
