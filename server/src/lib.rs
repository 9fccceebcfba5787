//! The aviary server: HTTP API (axum on tokio), job scheduling, storage (SQLite + files).
//! The `aviary` binary (`main.rs`, `cli/`) is built on it.

pub mod api;
pub mod bench;
pub mod client;
pub mod episode_log;
pub mod flights;
pub mod jobs;
pub mod serve;
pub mod storage;
pub mod token;
