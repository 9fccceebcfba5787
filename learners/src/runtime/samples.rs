//! Bounded sample channels: workers send batches of collected samples, learners consume
//! them; a full channel blocks its senders (back-pressure) instead of dropping batches.

use std::collections::VecDeque;
use std::sync::{Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use super::RuntimeError;
use super::cancel::Cancel;

/// How often a blocked send re-checks its [`Cancel`].
const POLL: Duration = Duration::from_millis(20);

/// One batch of samples a worker collected in one round.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SampleBatch {
    /// The worker that sent it.
    pub worker: String,
    /// The worker's round number (0-based over the whole run).
    pub round: u64,
    /// Version of the weights the worker flew.
    pub weights_version: u64,
    /// Task-specific metadata (JSON: episode counts, success, epsilon, ...).
    pub header: Vec<u8>,
    /// The samples (a task-specific shard, e.g. safetensors).
    pub payload: Vec<u8>,
}

/// Where workers send batches and learners take them from.
pub trait SampleChannel: Send + Sync {
    /// Enqueues `batch`, waiting while the channel is full. Returns
    /// [`RuntimeError::Cancelled`] if `cancel` is set before there is room; the batch is then
    /// not enqueued.
    fn send(&self, batch: SampleBatch, cancel: &Cancel) -> Result<(), RuntimeError>;

    /// The oldest queued batch, waiting up to `timeout` for one (`Ok(None)` on timeout).
    fn recv_timeout(&self, timeout: Duration) -> Result<Option<SampleBatch>, RuntimeError>;

    /// Every queued batch, oldest first, without waiting.
    fn drain(&self) -> Result<Vec<SampleBatch>, RuntimeError>;
}

/// Counters of a sample channel.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SampleStats {
    /// Batches enqueued.
    pub sent: u64,
    /// Batches taken by receivers.
    pub received: u64,
    /// Sends that found the channel full and waited.
    pub blocked_sends: u64,
    /// Seconds senders spent waiting for room.
    pub blocked_s: f64,
    /// The most batches ever queued at once.
    pub high_water: usize,
}

#[derive(Debug)]
struct State {
    queue: VecDeque<SampleBatch>,
    stats: SampleStats,
}

/// The in-process [`SampleChannel`]: a FIFO of at most `capacity` batches.
#[derive(Debug)]
pub struct LocalSamples {
    capacity: usize,
    state: Mutex<State>,
    not_full: Condvar,
    not_empty: Condvar,
}

impl LocalSamples {
    /// A channel that holds at most `capacity` batches (at least 1).
    pub fn new(capacity: usize) -> Self {
        Self {
            capacity: capacity.max(1),
            state: Mutex::new(State {
                queue: VecDeque::new(),
                stats: SampleStats::default(),
            }),
            not_full: Condvar::new(),
            not_empty: Condvar::new(),
        }
    }

    /// The most batches it queues before senders wait.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    fn lock(&self) -> Result<MutexGuard<'_, State>, RuntimeError> {
        self.state
            .lock()
            .map_err(|_| RuntimeError::Poisoned("samples"))
    }

    /// Batches queued now.
    pub fn len(&self) -> Result<usize, RuntimeError> {
        Ok(self.lock()?.queue.len())
    }

    /// Whether no batch is queued.
    pub fn is_empty(&self) -> Result<bool, RuntimeError> {
        Ok(self.len()? == 0)
    }

    /// The channel's counters.
    pub fn stats(&self) -> Result<SampleStats, RuntimeError> {
        Ok(self.lock()?.stats)
    }
}

impl SampleChannel for LocalSamples {
    fn send(&self, batch: SampleBatch, cancel: &Cancel) -> Result<(), RuntimeError> {
        let mut s = self.lock()?;
        let mut waited: Option<Instant> = None;
        while s.queue.len() >= self.capacity {
            if cancel.is_cancelled() {
                if let Some(t) = waited {
                    s.stats.blocked_s += t.elapsed().as_secs_f64();
                }
                return Err(RuntimeError::Cancelled);
            }
            if waited.is_none() {
                waited = Some(Instant::now());
                s.stats.blocked_sends += 1;
            }
            s = self
                .not_full
                .wait_timeout(s, POLL)
                .map_err(|_| RuntimeError::Poisoned("samples"))?
                .0;
        }
        if let Some(t) = waited {
            s.stats.blocked_s += t.elapsed().as_secs_f64();
        }
        s.queue.push_back(batch);
        s.stats.sent += 1;
        s.stats.high_water = s.stats.high_water.max(s.queue.len());
        drop(s);
        self.not_empty.notify_one();
        Ok(())
    }

    fn recv_timeout(&self, timeout: Duration) -> Result<Option<SampleBatch>, RuntimeError> {
        let deadline = Instant::now() + timeout;
        let mut s = self.lock()?;
        loop {
            if let Some(b) = s.queue.pop_front() {
                s.stats.received += 1;
                drop(s);
                self.not_full.notify_all();
                return Ok(Some(b));
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            s = self
                .not_empty
                .wait_timeout(s, deadline - now)
                .map_err(|_| RuntimeError::Poisoned("samples"))?
                .0;
        }
    }

    fn drain(&self) -> Result<Vec<SampleBatch>, RuntimeError> {
        let mut s = self.lock()?;
        let out: Vec<SampleBatch> = s.queue.drain(..).collect();
        s.stats.received += out.len() as u64;
        drop(s);
        self.not_full.notify_all();
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use super::*;

    fn batch(worker: &str, round: u64) -> SampleBatch {
        SampleBatch {
            worker: worker.into(),
            round,
            weights_version: round / 3,
            header: format!("{{\"round\":{round}}}").into_bytes(),
            payload: vec![round as u8; 16],
        }
    }

    /// Three fast senders into a channel of two against a slow receiver: every batch
    /// arrives exactly once, each sender's in order, and the senders were held back.
    #[test]
    fn loses_no_batch_under_back_pressure() -> Result<(), RuntimeError> {
        let ch = Arc::new(LocalSamples::new(2));
        let cancel = Cancel::new();
        let senders: Vec<_> = (0..3)
            .map(|k| {
                let (ch, cancel) = (ch.clone(), cancel.clone());
                std::thread::spawn(move || -> Result<(), RuntimeError> {
                    for r in 0..40 {
                        ch.send(batch(&format!("w{k}"), r), &cancel)?;
                    }
                    Ok(())
                })
            })
            .collect();
        let mut got: Vec<SampleBatch> = Vec::new();
        while got.len() < 120 {
            match ch.recv_timeout(Duration::from_secs(10))? {
                Some(b) => got.push(b),
                None => panic!("nothing arrived in 10 s after {} batches", got.len()),
            }
            assert!(ch.len()? <= 2);
            if got.len().is_multiple_of(10) {
                std::thread::sleep(Duration::from_millis(2));
            }
        }
        for s in senders {
            s.join().map_err(|_| RuntimeError::Poisoned("sender"))??;
        }
        for k in 0..3 {
            let rounds: Vec<u64> = got
                .iter()
                .filter(|b| b.worker == format!("w{k}"))
                .map(|b| b.round)
                .collect();
            assert_eq!(rounds, (0..40).collect::<Vec<_>>());
        }
        let stats = ch.stats()?;
        assert_eq!((stats.sent, stats.received), (120, 120));
        assert!(stats.blocked_sends > 0, "{stats:?}");
        assert!(stats.high_water <= 2);
        Ok(())
    }

    #[test]
    fn a_blocked_send_is_cancellable_and_enqueues_nothing() -> Result<(), RuntimeError> {
        let ch = LocalSamples::new(1);
        let cancel = Cancel::new();
        ch.send(batch("w", 0), &cancel)?;
        let c = cancel.clone();
        let t = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(50));
            c.cancel();
        });
        assert!(matches!(
            ch.send(batch("w", 1), &cancel),
            Err(RuntimeError::Cancelled)
        ));
        let _ = t.join();
        let left = ch.drain()?;
        assert_eq!(left.len(), 1);
        assert_eq!(left[0].round, 0);
        assert_eq!(ch.recv_timeout(Duration::from_millis(10))?, None);
        Ok(())
    }
}
