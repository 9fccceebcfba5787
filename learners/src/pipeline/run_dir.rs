//! A run's output directory: its configuration (a rerun must pass the same one), its stages'
//! checkpoint directories and its report.

use std::path::{Path, PathBuf};

use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::LearnError;

use super::progress::{Progress, check_cancelled};

/// The output directory of one training run.
#[derive(Debug, Clone)]
pub struct RunDir {
    root: PathBuf,
}

fn io(path: &Path, e: impl std::fmt::Display) -> LearnError {
    LearnError::Data {
        path: path.display().to_string(),
        problem: e.to_string(),
    }
}

/// Writes `bytes` to `path` through a temporary file and a rename, so a crash never leaves a
/// half-written file under the final name.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), LearnError> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, bytes).map_err(|e| io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| io(path, e))
}

impl RunDir {
    /// Opens (or creates) `root` for a run of `config`: a new directory records the config in
    /// `config.json`; an existing one must hold the same config (resuming), else this fails
    /// naming the directory.
    pub fn open<C>(root: &Path, config: &C) -> Result<Self, LearnError>
    where
        C: Serialize + DeserializeOwned + PartialEq,
    {
        std::fs::create_dir_all(root).map_err(|e| io(root, e))?;
        let dir = Self {
            root: root.to_path_buf(),
        };
        let path = dir.config_path();
        if path.exists() {
            let old: C = dir.read_config()?;
            if &old != config {
                return Err(io(
                    &path,
                    "this directory holds a run with another configuration; pass the same config to resume, or another --out",
                ));
            }
        } else {
            let json = serde_json::to_string_pretty(config).map_err(|e| io(&path, e))?;
            write_atomic(&path, json.as_bytes())?;
        }
        Ok(dir)
    }

    /// An existing run directory, for reading what it holds.
    pub fn existing(root: &Path) -> Result<Self, LearnError> {
        let dir = Self {
            root: root.to_path_buf(),
        };
        if !dir.config_path().exists() {
            return Err(io(root, "is not a training run (no config.json)"));
        }
        Ok(dir)
    }

    /// The directory.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `config.json`.
    pub fn config_path(&self) -> PathBuf {
        self.root.join("config.json")
    }

    /// The configuration the run was started with.
    pub fn read_config<C: DeserializeOwned>(&self) -> Result<C, LearnError> {
        let p = self.config_path();
        let text = std::fs::read_to_string(&p).map_err(|e| io(&p, e))?;
        serde_json::from_str(&text).map_err(|e| io(&p, format!("not this task's config: {e}")))
    }

    /// The directory of stage or artefact `name`.
    pub fn path(&self, name: &str) -> PathBuf {
        self.root.join(name)
    }

    /// Whether stage `name` finished (its directory holds a checkpoint `config.json`).
    pub fn finished(&self, name: &str) -> bool {
        self.path(name).join("config.json").exists()
    }

    /// Runs stage `name` unless it finished before: a stage is finished when its directory
    /// holds a checkpoint `config.json`, in which case `load` reads it back; otherwise the
    /// progress bar starts with `total` units and `train` produces and saves it into the
    /// stage directory (atomically, e.g. with [`crate::checkpoint::save`]).
    pub fn stage<T>(
        &self,
        name: &str,
        total: u64,
        progress: &mut dyn Progress,
        load: impl FnOnce(&Path) -> Result<T, LearnError>,
        train: impl FnOnce(&Path, &mut dyn Progress) -> Result<T, LearnError>,
    ) -> Result<T, LearnError> {
        let dir = self.path(name);
        if self.finished(name) {
            return load(&dir);
        }
        check_cancelled(progress)?;
        progress.stage(name, total);
        train(&dir, progress)
    }

    /// The report of a run that finished (`report.json`, written after every stage), or
    /// `None` while it has not: a report that does not parse as `R` (written by another
    /// version, or cut short) counts as not finished, so the run evaluates again.
    pub fn finished_report<R: DeserializeOwned>(&self) -> Option<R> {
        let text = std::fs::read_to_string(self.path("report.json")).ok()?;
        serde_json::from_str(&text).ok()
    }

    /// Writes `report.json` and `report.md`.
    pub fn write_report<R: Serialize>(&self, report: &R, markdown: &str) -> Result<(), LearnError> {
        let p = self.path("report.json");
        let json = serde_json::to_string_pretty(report).map_err(|e| io(&p, e))?;
        write_atomic(&p, json.as_bytes())?;
        write_atomic(&self.path("report.md"), markdown.as_bytes())
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::pipeline::Silent;

    #[test]
    fn a_rerun_needs_the_same_config_and_skips_finished_stages() {
        let tmp = std::env::temp_dir().join(format!("aviary-rundir-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&tmp);
        let cfg = serde_json::json!({"steps": 3});
        let run = RunDir::open(&tmp, &cfg).unwrap();
        let err = RunDir::open(&tmp, &serde_json::json!({"steps": 4})).unwrap_err();
        assert!(err.to_string().contains("another configuration"), "{err}");
        let mut trained = 0;
        for _ in 0..2 {
            let v = run
                .stage(
                    "a",
                    1,
                    &mut Silent,
                    |_| Ok(7),
                    |dir, _| {
                        trained += 1;
                        std::fs::create_dir_all(dir).unwrap();
                        std::fs::write(dir.join("config.json"), "{}").unwrap();
                        Ok(7)
                    },
                )
                .unwrap();
            assert_eq!(v, 7);
        }
        assert_eq!(trained, 1);
        assert_eq!(run.read_config::<serde_json::Value>().unwrap(), cfg);
        let _ = std::fs::remove_dir_all(&tmp);
    }
}
