//! The Python package's pytest suite (`python/tests/test_*.py`) against the extension this
//! very build produced: the package is assembled under the target directory (its Python
//! sources, and `lib_aviary.so` as `aviary/_aviary.so`), so `cargo test` checks exactly the
//! Rust it just compiled, without a second build by maturin. A server for the client tests
//! runs on a port the OS picks on 127.0.0.1.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::Command;

use aviary_tests::python::{python, workspace_root};
use aviary_tests::server::Server;

/// `target/<profile>/`, where cargo put the extension.
fn profile_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap_or_default();
    exe.parent()
        .and_then(Path::parent)
        .map(Path::to_path_buf)
        .unwrap_or_default()
}

/// The extension cargo built last: in `deps/` when built for aviary-tests (its dependency),
/// in the profile directory when built on its own (`cargo build -p aviary-python`).
fn extension() -> PathBuf {
    let dir = profile_dir();
    let newest = [dir.join("deps/lib_aviary.so"), dir.join("lib_aviary.so")]
        .into_iter()
        .filter_map(|p| Some((std::fs::metadata(&p).ok()?.modified().ok()?, p)))
        .max();
    match newest {
        Some((_, p)) => p,
        None => panic!(
            "{}/deps/lib_aviary.so is missing: run the tests with `cargo test --workspace` \
             (it builds the extension)",
            dir.display()
        ),
    }
}

/// The package as `pip install ./python` lays it out, under `dir`.
fn assemble_package(dir: &Path) -> PathBuf {
    let so = extension();
    let pkg = dir.join("aviary");
    let _ = std::fs::remove_dir_all(dir);
    std::fs::create_dir_all(&pkg).unwrap();
    let src = workspace_root().join("python/python/aviary");
    for entry in std::fs::read_dir(&src).unwrap().flatten() {
        let p = entry.path();
        if p.extension().is_some_and(|e| e == "py") {
            std::fs::copy(&p, pkg.join(entry.file_name())).unwrap();
        }
    }
    std::fs::copy(&so, pkg.join("_aviary.so")).unwrap();
    dir.to_path_buf()
}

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
