//! The Python environment that `./test` creates in `target/python` (pinned in
//! `tests/python/requirements.txt`): the tests that check aviary from Python's side (the API
//! fuzzer, a generated client) run its programs, and fail naming the command to run when it is
//! missing rather than skipping themselves.

use std::path::{Path, PathBuf};

/// The workspace root.
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_default()
}

/// The environment's Python interpreter: `AVIARY_PYTHON` (set by `./test`), else
/// `target/python/bin/python` of an earlier `./test`.
pub fn python() -> PathBuf {
    let p = std::env::var_os("AVIARY_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace_root().join("target/python/bin/python"));
    assert!(
        p.is_file(),
        "the Python test environment is missing ({}): run ./test, which creates it from \
         tests/python/requirements.txt",
        p.display()
    );
    p
}

/// A program installed in the environment (`st`, `openapi-python-client`).
pub fn program(name: &str) -> PathBuf {
    let py = python();
    let bin = py.parent().map(|d| d.join(name)).unwrap_or_default();
    assert!(
        bin.is_file(),
        "{} is missing from the Python test environment: run ./test, which installs \
         tests/python/requirements.txt",
        bin.display()
    );
    bin
}
