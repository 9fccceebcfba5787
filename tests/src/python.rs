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
pub fn assemble_package(dir: &Path) -> PathBuf {
    let so = extension();
    let pkg = dir.join("aviary");
    let _ = std::fs::remove_dir_all(dir);
    std::fs::create_dir_all(&pkg).unwrap_or_else(|e| panic!("{}: {e}", pkg.display()));
    let src = workspace_root().join("python/python/aviary");
    for entry in std::fs::read_dir(&src)
        .unwrap_or_else(|e| panic!("{}: {e}", src.display()))
        .flatten()
    {
        let p = entry.path();
        if p.extension().is_some_and(|e| e == "py") {
            std::fs::copy(&p, pkg.join(entry.file_name()))
                .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        }
    }
    std::fs::copy(&so, pkg.join("_aviary.so")).unwrap_or_else(|e| panic!("{}: {e}", so.display()));
    dir.to_path_buf()
}

/// Generates a Python client of the server at `addr` from its `/openapi.json` with
/// openapi-python-client, as the package `aviary_client` under `dir`; returns the generator's
/// output. Panics when it fails or warns that it left a part of the document out (test
/// helper).
pub fn generate_client(addr: &str, dir: &Path) -> String {
    let doc = crate::server::request(addr, "GET", "/openapi.json", None, &[], None);
    assert_eq!(doc.status, 200);
    std::fs::create_dir_all(dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
    std::fs::write(dir.join("openapi.json"), &doc.body)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
    let generator = program("openapi-python-client");
    // Its post-generation formatter (ruff) is installed beside it.
    let path = std::env::var_os("PATH").unwrap_or_default();
    let mut dirs: Vec<PathBuf> = generator.parent().map(PathBuf::from).into_iter().collect();
    dirs.extend(std::env::split_paths(&path));
    let out = std::process::Command::new(&generator)
        .current_dir(dir)
        .env("PATH", std::env::join_paths(dirs).unwrap_or_default())
        .args(["generate", "--path", "openapi.json", "--meta", "none"])
        // The generator reads only a few media types; object crops (image/png) are bytes
        // to it, as octet-stream downloads are (its documented content_type_overrides).
        .arg("--config")
        .arg(workspace_root().join("tests/python/openapi_client_config.json"))
        .args(["--output-path", "aviary_client", "--overwrite"])
        .output()
        .unwrap_or_else(|e| panic!("openapi-python-client: {e}"));
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        out.status.success(),
        "openapi-python-client failed:\n{text}"
    );
    // The generator warns about what it cannot model; nothing may be left out.
    assert!(
        !text.contains("Warning"),
        "the generator skipped parts of the document:\n{text}"
    );
    text
}
