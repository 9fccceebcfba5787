//! The step checkpoints of a stage that trains in steps (`<stage>/step-N/`): the newest two
//! are kept, so a crash while writing one still leaves a complete predecessor, and on request
//! every N-th, for learning curves.

use std::path::{Path, PathBuf};

use crate::LearnError;
use crate::checkpoint;

/// Step checkpoints under one stage directory.
#[derive(Debug, Clone)]
pub struct StepCheckpoints {
    root: PathBuf,
    keep: usize,
    keep_every: u64,
}

impl StepCheckpoints {
    /// The checkpoints under `root`, keeping the newest two.
    pub fn new(root: &Path) -> Self {
        Self {
            root: root.to_path_buf(),
            keep: 2,
            keep_every: 0,
        }
    }

    /// These checkpoints, also keeping every step that is a multiple of `every` (0: none).
    pub fn keeping_every(mut self, every: u64) -> Self {
        self.keep_every = every;
        self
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
    /// `keep` checkpoints and the multiples of `keep_every`.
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
        let kept = |s: u64| self.keep_every > 0 && s.is_multiple_of(self.keep_every);
        for s in steps.iter().rev().skip(self.keep).filter(|s| !kept(**s)) {
            let _ = std::fs::remove_dir_all(self.dir(*s));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn saved(keep_every: u64) -> Vec<String> {
        let root =
            std::env::temp_dir().join(format!("aviary-steps-{}-{keep_every}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let steps = StepCheckpoints::new(&root).keeping_every(keep_every);
        for s in 1..=7 {
            steps
                .save(s, |d| {
                    std::fs::create_dir_all(d).unwrap();
                    Ok(())
                })
                .unwrap();
        }
        let mut names: Vec<String> = std::fs::read_dir(&root)
            .unwrap()
            .flatten()
            .filter_map(|e| e.file_name().to_str().map(str::to_owned))
            .collect();
        names.sort();
        let _ = std::fs::remove_dir_all(&root);
        names
    }

    #[test]
    fn the_newest_two_are_kept_and_on_request_every_nth() {
        let name = |s: u64| checkpoint::step_name(s);
        assert_eq!(saved(0), vec![name(6), name(7)]);
        assert_eq!(saved(3), vec![name(3), name(6), name(7)]);
        assert_eq!(saved(2), vec![name(2), name(4), name(6), name(7)]);
    }
}
