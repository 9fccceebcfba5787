//! `aviary`: the command-line entry point.
//!
//! Exit codes: 0 success, 1 internal failure, 2 bad input (the message names the field).

mod cli;

use std::process::ExitCode;

fn main() -> ExitCode {
    cli::main()
}
