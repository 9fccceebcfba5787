//! SuReAL's resumable state on disk, so a run killed or stopped at any point continues with
//! both learners, their optimiser states and the grown dataset:
//! - `visited.journal`: every visited-state batch the supervised learner took in, in order
//!   (the runtime's [`SampleJournal`]: fsynced, checksummed, a torn tail cut off);
//! - `rl/step-N/`: the RL learner after N iterations (Stage 2 with its parameter ids, PPO's
//!   Adam state and update count), written by the RL side every `checkpoint_every`
//!   iterations and when it stops;
//! - `stage1/step-N/`: the supervised learner at step N (weights, Adam state) with the
//!   publication version and the loss history, written at every publication and at the end.
//!
//! The two learners checkpoint independently (they run asynchronously), so resuming picks the
//! newest RL checkpoint whose iterations are all in the journal and drops journal records of
//! later iterations: those are flown again, and nothing in the dataset is counted twice.

use std::path::{Path, PathBuf};

use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use crate::LearnError;
use crate::checkpoint;
use crate::pipeline::StepCheckpoints;
use crate::pvn::oracle_data::{OracleEpisode, decode_shard};
use crate::pvn::stage1::{Stage1Config, Stage1Trainer};
use crate::runtime::journal::SampleJournal;
use crate::runtime::samples::SampleBatch;
use crate::text::Vocabulary;

use super::rl_learner::{RlIterationReport, RlLearner, RlLearnerConfig};

/// What the supervised learner's checkpoint carries besides its weights.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SupervisedProgress {
    /// Version of its newest publication.
    pub version: u64,
    /// Publications so far (the starting weights included).
    pub published: u64,
    /// Supervised steps taken inside SuReAL.
    pub steps: u64,
    /// Mean loss of each supervised epoch so far, nats per step.
    pub losses: Vec<f64>,
}

/// What a run found in its state directory.
pub struct Resumed {
    /// The RL learner to continue with (`None`: start fresh).
    pub rl: Option<RlLearner>,
    /// The supervised learner to continue with and its progress (`None`: the given start).
    pub supervised: Option<(Stage1Trainer, SupervisedProgress)>,
    /// The visited-state batches already taken in, in order (iterations `0..rl`'s count).
    pub batches: Vec<SampleBatch>,
}

/// A run's state directory, open for writing.
pub struct SurealState {
    dir: PathBuf,
    journal: SampleJournal,
}

fn io(path: &Path, e: impl std::fmt::Display) -> LearnError {
    LearnError::Data {
        path: path.display().to_string(),
        problem: e.to_string(),
    }
}

impl SurealState {
    /// Opens (or creates) `dir` and reads back what an earlier run left there.
    pub fn open(
        dir: &Path,
        rl_cfg: &RlLearnerConfig,
        stage1_cfg: &Stage1Config,
        vocabulary: usize,
        seed: u64,
        device: &Device,
    ) -> Result<(Self, Resumed), LearnError> {
        std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
        let (mut journal, batches) = SampleJournal::open(&dir.join("visited.journal"))?;
        // Batches arrive in iteration order; the leading run of rounds 0, 1, 2, ... is what
        // an RL checkpoint may rely on.
        let contiguous = batches
            .iter()
            .enumerate()
            .take_while(|(i, b)| b.round == *i as u64)
            .count() as u64;
        let rl_dir = dir.join("rl");
        let rl = match newest_at_most(&rl_dir, contiguous) {
            Some(ck) => Some(RlLearner::load(rl_cfg.clone(), &ck, device, seed)?),
            None => None,
        };
        let keep = rl.as_ref().map_or(0, |l| l.iterations() as usize);
        let mut batches = batches;
        if batches.len() > keep {
            batches.truncate(keep);
            journal.truncate(keep)?;
        }
        let supervised = match StepCheckpoints::new(&dir.join("stage1")).latest() {
            Some(ck) => {
                let t = Stage1Trainer::resume(&ck, stage1_cfg, vocabulary, seed, device)?;
                let meta = checkpoint::load_config(&ck)?.metadata;
                let progress = meta
                    .get("sureal")
                    .and_then(|v| serde_json::from_value(v.clone()).ok())
                    .ok_or_else(|| io(&ck, "no SuReAL progress in its metadata"))?;
                Some((t, progress))
            }
            None => None,
        };
        let resumed = Resumed {
            rl,
            supervised,
            batches,
        };
        Ok((
            Self {
                dir: dir.to_path_buf(),
                journal,
            },
            resumed,
        ))
    }

    /// Records a batch the supervised learner takes in (durably, before it is used).
    pub fn record(&mut self, batch: &SampleBatch) -> Result<(), LearnError> {
        Ok(self.journal.append(batch)?)
    }

    /// Saves the supervised learner with its progress.
    pub fn save_supervised(
        &self,
        trainer: &Stage1Trainer,
        vocab: &Vocabulary,
        progress: &SupervisedProgress,
    ) -> Result<(), LearnError> {
        let meta = serde_json::json!({ "sureal": progress });
        StepCheckpoints::new(&self.dir.join("stage1"))
            .save(trainer.step, |d| trainer.save(d, vocab, meta))
    }

    /// Where the RL side writes its checkpoints.
    pub fn rl_checkpoints(&self) -> RlCheckpoints {
        RlCheckpoints {
            steps: StepCheckpoints::new(&self.dir.join("rl")),
        }
    }
}

/// The RL learner's checkpoints (a handle the RL thread owns).
pub struct RlCheckpoints {
    steps: StepCheckpoints,
}

impl RlCheckpoints {
    /// Saves `learner` under its iteration count.
    pub fn save(&self, learner: &RlLearner) -> Result<(), LearnError> {
        self.steps.save(learner.iterations(), |d| learner.save(d))
    }
}

/// The newest complete `step-N` checkpoint of `root` with `N <= max`.
fn newest_at_most(root: &Path, max: u64) -> Option<PathBuf> {
    std::fs::read_dir(root)
        .ok()?
        .flatten()
        .filter_map(|e| {
            let n = e
                .file_name()
                .to_str()?
                .strip_prefix("step-")?
                .parse::<u64>()
                .ok()?;
            checkpoint::load_config(&e.path()).ok()?;
            Some((n, e.path()))
        })
        .filter(|(n, _)| *n <= max)
        .max_by_key(|(n, _)| *n)
        .map(|(_, p)| p)
}

/// A batch's iteration report and visited episodes.
pub fn unpack(batch: &SampleBatch) -> Result<(RlIterationReport, Vec<OracleEpisode>), LearnError> {
    let r = serde_json::from_slice(&batch.header).map_err(|e| LearnError::Data {
        path: format!("sureal batch {}", batch.round),
        problem: e.to_string(),
    })?;
    let visited = decode_shard(&batch.payload).map_err(LearnError::Sim)?;
    Ok((r, visited))
}
