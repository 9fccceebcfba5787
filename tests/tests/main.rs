//! The cross-crate end-to-end tests, as one test binary: each file of this folder is a module of
//! it, so the suite links one executable per crate rather than one per file (linking is most of a
//! cold build on two cores). One file's tests: `cargo test -p aviary-tests --test end_to_end
//! <file>::`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod api_contract;
mod determinism;
mod flights;
mod grounding_job;
mod objects_api;
mod pvn2_job;
mod python_package;
mod ray_executor;
mod server;
mod structure;
mod web_ui;
