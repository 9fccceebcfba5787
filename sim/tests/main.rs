//! aviary-sim's integration tests, as one test binary: each file of this folder is a module of it,
//! so the suite links one executable per crate rather than one per file (linking is most of a cold
//! build on two cores). One file's tests: `cargo test -p aviary-sim --test sim <file>::`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod ar;
mod experts;
mod object_database;
mod render;
mod vision;
