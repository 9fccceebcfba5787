//! aviary-learners' integration tests, as one test binary: each file of this folder is a module of
//! it, so the suite links one executable per crate rather than one per file (linking is most of a
//! cold build on two cores). One file's tests: `cargo test -p aviary-learners --test learners
//! <file>::`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod checkpoint;
mod grounding;
mod kernel_reference;
mod models;
mod orchard_learning;
mod pvn_bc;
mod pvn_learning;
mod pvn_maps;
mod pvn_oracle;
mod pvn_pipeline;
mod pvn_stage1_learning;
mod training_determinism;
