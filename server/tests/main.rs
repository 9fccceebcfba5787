//! aviary-server's integration tests (the `aviary` binary as outside tools run it), as one
//! test binary: each file of this folder is a module of it, so the suite links one executable
//! per crate rather than one per file (linking is most of a cold build on two cores). One
//! file's tests: `cargo test -p aviary-server --test server <file>::`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod cli;
mod train_resume;
