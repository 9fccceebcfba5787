//! The step checkpoints of a stage that trains in steps (`<stage>/step-N/`): the newest two
//! are kept, so a crash while writing one still leaves a complete predecessor.

use std::path::{Path, PathBuf};

use crate::LearnError;
use crate::checkpoint;

/// Step checkpoints under one stage directory.
#[derive(Debug, Clone)]
pub struct StepCheckpoints {
    root: PathBuf,
    keep: usize,
}

impl StepCheckpoints {
    /// The checkpoints under `root`, keeping the newest two.
    pub fn new(root: &Path) -> Self {
        Self {
            root: root.to_path_buf(),
            keep: 2,
        }
    }

    /// The stage directory.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// The newest complete checkpoint, if any.
    pub fn latest(&self) -> Option<PathBuf> {
        checkpoint::latest(&self.root)
    }

    /// The directory for the checkpoint of `step`.
    pub fn dir(&self, step: u64) -> PathBuf {
        self.root.join(checkpoint::step_name(step))
    }

    /// Saves step `step` with `save` (given its directory), then removes all but the newest
    /// `keep` checkpoints.
    pub fn save(
        &self,
        step: u64,
        save: impl FnOnce(&Path) -> Result<(), LearnError>,
    ) -> Result<(), LearnError> {
        save(&self.dir(step))?;
        let mut steps: Vec<u64> = std::fs::read_dir(&self.root)
            .map_err(|e| LearnError::Checkpoint {
                path: self.root.display().to_string(),
                problem: e.to_string(),
            })?
            .flatten()
            .filter_map(|e| {
                e.file_name()
                    .to_str()?
                    .strip_prefix("step-")?
                    .parse::<u64>()
                    .ok()
            })
            .collect();
        steps.sort_unstable();
        for s in steps.iter().rev().skip(self.keep) {
            let _ = std::fs::remove_dir_all(self.dir(*s));
        }
        Ok(())
    }
}
