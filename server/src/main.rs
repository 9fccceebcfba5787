//! `aviary`: the command-line entry point.
//!
//! Exit codes: 0 success, 1 internal failure, 2 bad input (the message names the field).
//! Logs go to stderr (filter with `RUST_LOG`, default `info`); results go to stdout.

mod cli;

use std::io::IsTerminal;
use std::process::ExitCode;

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| {
                tracing_subscriber::EnvFilter::new("info,wgpu_core=warn,wgpu_hal=warn,naga=warn")
            }),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .init();
    cli::main()
}
