//! Versioned weight channels: a learner publishes, workers read the newest.

use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use super::RuntimeError;
use super::cancel::Cancel;

/// How often a blocking wait re-checks its [`Cancel`].
const POLL: Duration = Duration::from_millis(20);

/// One publication of a learner's weights: named parts (e.g. `segmenter`, `student`), each
/// the safetensors bytes of one network. Clones share the bytes.
#[derive(Debug, Clone, PartialEq)]
pub struct Weights {
    /// Strictly increases from one publication on a channel to the next.
    pub version: u64,
    /// The learner's optimisation steps when it published.
    pub step: u64,
    /// `(name, safetensors bytes)` of each network, in the publisher's order.
    pub parts: Vec<(String, Arc<Vec<u8>>)>,
}

impl Weights {
    /// The bytes of the part called `name`.
    pub fn part(&self, name: &str) -> Option<&Arc<Vec<u8>>> {
        self.parts.iter().find(|(n, _)| n == name).map(|(_, b)| b)
    }

    /// Total size of the parts, bytes.
    pub fn byte_len(&self) -> usize {
        self.parts.iter().map(|(_, b)| b.len()).sum()
    }
}

/// Where learners publish weights and workers fetch them. Readers only ever see the newest
/// publication: versions they skipped are gone, and no read returns a version older than one
/// the channel already handed out.
pub trait WeightChannel: Send + Sync {
    /// Makes `weights` the newest. Its version must be greater than every earlier one
    /// ([`RuntimeError::StaleVersion`] otherwise, and nothing changes).
    fn publish(&self, weights: Weights) -> Result<(), RuntimeError>;

    /// The newest weights, if any were published.
    fn latest(&self) -> Result<Option<Weights>, RuntimeError>;

    /// The newest weights if their version is greater than `seen` (`None`: any), waiting up
    /// to `timeout` for a publication; `Ok(None)` on timeout, [`RuntimeError::Cancelled`] when
    /// `cancel` is set while waiting.
    fn wait_newer(
        &self,
        seen: Option<u64>,
        timeout: Duration,
        cancel: &Cancel,
    ) -> Result<Option<Weights>, RuntimeError>;
}

/// Counters of a weight channel.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct WeightStats {
    /// Publications accepted.
    pub published: u64,
    /// Publications refused as not newer than the latest.
    pub refused: u64,
}

#[derive(Debug, Default)]
struct State {
    latest: Option<Weights>,
    stats: WeightStats,
}

/// The in-process [`WeightChannel`].
#[derive(Debug, Default)]
pub struct LocalWeights {
    state: Mutex<State>,
    published: Condvar,
}

impl LocalWeights {
    /// An empty channel.
    pub fn new() -> Self {
        Self::default()
    }

    fn lock(&self) -> Result<MutexGuard<'_, State>, RuntimeError> {
        self.state
            .lock()
            .map_err(|_| RuntimeError::Poisoned("weights"))
    }

    /// The channel's counters.
    pub fn stats(&self) -> Result<WeightStats, RuntimeError> {
        Ok(self.lock()?.stats)
    }
}

fn newer(w: &Option<Weights>, seen: Option<u64>) -> Option<Weights> {
    w.as_ref()
        .filter(|w| seen.is_none_or(|s| w.version > s))
        .cloned()
}

impl WeightChannel for LocalWeights {
    fn publish(&self, weights: Weights) -> Result<(), RuntimeError> {
        let mut s = self.lock()?;
        if let Some(latest) = &s.latest
            && weights.version <= latest.version
        {
            let latest = latest.version;
            s.stats.refused += 1;
            return Err(RuntimeError::StaleVersion {
                got: weights.version,
                latest,
            });
        }
        s.latest = Some(weights);
        s.stats.published += 1;
        drop(s);
        self.published.notify_all();
        Ok(())
    }

    fn latest(&self) -> Result<Option<Weights>, RuntimeError> {
        Ok(self.lock()?.latest.clone())
    }

    fn wait_newer(
        &self,
        seen: Option<u64>,
        timeout: Duration,
        cancel: &Cancel,
    ) -> Result<Option<Weights>, RuntimeError> {
        let deadline = Instant::now() + timeout;
        let mut s = self.lock()?;
        loop {
            if let Some(w) = newer(&s.latest, seen) {
                return Ok(Some(w));
            }
            if cancel.is_cancelled() {
                return Err(RuntimeError::Cancelled);
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            let wait = (deadline - now).min(POLL);
            s = self
                .published
                .wait_timeout(s, wait)
                .map_err(|_| RuntimeError::Poisoned("weights"))?
                .0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn w(version: u64) -> Weights {
        Weights {
            version,
            step: version * 10,
            parts: vec![("net".into(), Arc::new(vec![version as u8; 4]))],
        }
    }

    #[test]
    fn refuses_versions_that_are_not_newer() -> Result<(), RuntimeError> {
        let ch = LocalWeights::new();
        ch.publish(w(3))?;
        assert!(matches!(
            ch.publish(w(3)),
            Err(RuntimeError::StaleVersion { got: 3, latest: 3 })
        ));
        assert!(matches!(
            ch.publish(w(1)),
            Err(RuntimeError::StaleVersion { .. })
        ));
        assert_eq!(ch.latest()?.map(|w| w.version), Some(3));
        assert_eq!(
            ch.stats()?,
            WeightStats {
                published: 1,
                refused: 2
            }
        );
        Ok(())
    }

    /// A reader polling while a writer publishes 1..=200 sees a strictly increasing sequence
    /// of versions (skipping some when it was slower), ending with the last.
    #[test]
    fn readers_see_versions_in_order_or_skip_to_the_newest() -> Result<(), RuntimeError> {
        let ch = Arc::new(LocalWeights::new());
        let cancel = Cancel::new();
        let writer = {
            let ch = ch.clone();
            std::thread::spawn(move || -> Result<(), RuntimeError> {
                for v in 1..=200 {
                    ch.publish(w(v))?;
                    if v.is_multiple_of(7) {
                        std::thread::sleep(Duration::from_micros(300));
                    }
                }
                Ok(())
            })
        };
        let mut seen = Vec::new();
        while seen.last() != Some(&200) {
            if let Some(got) =
                ch.wait_newer(seen.last().copied(), Duration::from_secs(5), &cancel)?
            {
                assert_eq!(got.part("net").map(|b| b[0]), Some(got.version as u8));
                seen.push(got.version);
            } else {
                panic!("no publication within 5 s after version {:?}", seen.last());
            }
        }
        writer
            .join()
            .map_err(|_| RuntimeError::Poisoned("writer"))??;
        assert!(seen.windows(2).all(|p| p[0] < p[1]), "{seen:?}");
        assert_eq!(
            ch.wait_newer(Some(200), Duration::from_millis(30), &cancel)?,
            None
        );
        Ok(())
    }

    #[test]
    fn a_wait_returns_when_cancelled() {
        let ch = LocalWeights::new();
        let cancel = Cancel::new();
        let c = cancel.clone();
        let t = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(50));
            c.cancel();
        });
        let started = Instant::now();
        let r = ch.wait_newer(None, Duration::from_secs(30), &cancel);
        assert!(matches!(r, Err(RuntimeError::Cancelled)));
        assert!(started.elapsed() < Duration::from_secs(5));
        let _ = t.join();
    }
}
