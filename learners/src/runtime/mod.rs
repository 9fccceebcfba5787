//! The actor/learner runtime every asynchronous training method runs on (orchard DAgger now;
//! SuReAL's supervised and RL learners next).
//!
//! Learners publish versioned weights on a [`weights::WeightChannel`]; rollout workers
//! ([`worker::run_rollout_worker`]) fly batches of episodes with the newest weights they have
//! and send what they collected as [`samples::SampleBatch`]es down a bounded
//! [`samples::SampleChannel`], blocking when the learner falls behind (back-pressure, never
//! dropping a batch); a [`cancel::Cancel`] stops every loop that holds it; a
//! [`journal::SampleJournal`] keeps every batch a learner consumed on disk so a killed run
//! resumes with the same data. Everything that crosses a channel is bytes (safetensors
//! weights, dataset shards, JSON headers), so another implementation of the two channel
//! traits can carry them between processes or machines.

pub mod cancel;
pub mod journal;
pub mod samples;
pub mod weights;
pub mod worker;

/// Errors of the runtime's channels and journal.
#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    /// The operation was cancelled before it completed (a send that was cancelled did not
    /// enqueue its batch: the caller still owns it).
    #[error("cancelled")]
    Cancelled,
    /// A weight version was published that is not newer than the latest.
    #[error("weights version {got} is not newer than the latest published, {latest}")]
    StaleVersion {
        /// The version offered.
        got: u64,
        /// The latest published version.
        latest: u64,
    },
    /// A lock was poisoned by a thread that panicked while holding it.
    #[error("channel {0} is unusable: a thread panicked while holding it")]
    Poisoned(&'static str),
    /// The journal file could not be read or written.
    #[error("sample journal {path}: {problem}")]
    Journal {
        /// The file.
        path: String,
        /// What went wrong.
        problem: String,
    },
}
