//! The Python package's pytest suite (`python/tests/test_*.py`) against the extension this
//! very build produced: the package is assembled under the target directory (its Python
//! sources, and `lib_aviary.so` as `aviary/_aviary.so`), so `cargo test` checks exactly the
//! Rust it just compiled, without a second build by maturin. A server for the client tests
//! runs on a port the OS picks on 127.0.0.1.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;
use std::process::Command;

use aviary_tests::python::{assemble_package, python, workspace_root};
use aviary_tests::server::Server;

#[test]
fn the_python_package_passes_its_pytest_suite() {
    let root = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("python-package");
    let site = assemble_package(&root.join("site"));
    let data = root.join("server-data");
    let _ = std::fs::remove_dir_all(&data);
    let server = Server::start(&data, "python-tests", &[]);
    let status = Command::new(python())
        .args([
            "-m",
            "pytest",
            "-q",
            "-p",
            "no:cacheprovider",
            "-W",
            "error::DeprecationWarning",
        ])
        .arg(workspace_root().join("python/tests"))
        .env("PYTHONPATH", &site)
        .env("AVIARY_TEST_SERVER", format!("http://{}", server.addr))
        .env("AVIARY_TEST_TOKEN", &server.token)
        .env("AVIARY_TEST_TMP", root.join("pytest-tmp"))
        .env("AVIARY_REPO", workspace_root())
        .status()
        .expect("pytest starts");
    assert!(status.success(), "pytest failed: {status}");
}
