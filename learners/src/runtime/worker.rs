//! The rollout worker's loop, the same for every task: take the newest weights, fly one
//! round with them, send its samples (waiting while the learner is behind), repeat.

use std::time::{Duration, Instant};

use super::RuntimeError;
use super::cancel::Cancel;
use super::samples::{SampleBatch, SampleChannel};
use super::weights::{WeightChannel, Weights};

/// How long a worker without weights waits for the first publication between checks of its
/// [`Cancel`].
const FIRST_WEIGHTS_POLL: Duration = Duration::from_millis(50);

/// What one task's rollouts need from the runtime's loop.
pub trait Rollout {
    /// The networks built from a publication (rebuilt only when a newer one arrives).
    type Networks;
    /// The task's error type; channel errors convert into it.
    type Error: From<RuntimeError>;

    /// Builds networks from published weights.
    fn load(&mut self, weights: &Weights) -> Result<Self::Networks, Self::Error>;

    /// Flies round `round` with `networks` (built from publication `version`) and returns
    /// what it collected.
    fn fly(
        &mut self,
        networks: &Self::Networks,
        version: u64,
        round: u64,
    ) -> Result<SampleBatch, Self::Error>;
}

/// What a worker did before it stopped.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct WorkerReport {
    /// Rounds flown and sent.
    pub rounds: u64,
    /// Publications loaded (each newer than the one before).
    pub loads: u64,
    /// Every weight version a round flew with, in order (never decreasing).
    pub versions: Vec<u64>,
    /// Seconds spent flying rounds.
    pub flying_s: f64,
    /// Seconds spent waiting for weights or for room in the sample channel.
    pub waiting_s: f64,
}

/// How a worker paces its rounds against the learner's publications.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Pace {
    /// Fly round after round with the newest weights there are (several rounds per version
    /// when the learner is slow, skipping versions when it is fast): nobody waits, and what
    /// flies depends on timing.
    #[default]
    Newest,
    /// Fly exactly one round per publication, waiting for the next one after each round: a
    /// learner that publishes version k + 1 only once it has round k makes every round's
    /// weights, and so the whole run, independent of timing.
    EachVersion,
}

/// Runs `rollout` from round `first_round` until `cancel` is set: before each round it picks
/// up the newest weights on `weights` (waiting for the first publication; with
/// [`Pace::EachVersion`], for a newer one after every round), and after it the round's batch
/// goes to `samples`. A round in flight when `cancel` is set is finished and, if the channel
/// has room, sent; a send still blocked at cancellation is dropped.
pub fn run_rollout_worker<R: Rollout>(
    rollout: &mut R,
    weights: &dyn WeightChannel,
    samples: &dyn SampleChannel,
    cancel: &Cancel,
    first_round: u64,
    pace: Pace,
) -> Result<WorkerReport, R::Error> {
    let mut report = WorkerReport::default();
    let mut current: Option<(u64, R::Networks)> = None;
    let mut round = first_round;
    while !cancel.is_cancelled() {
        let seen = current.as_ref().map(|(v, _)| *v);
        let wait = if seen.is_none() || pace == Pace::EachVersion {
            FIRST_WEIGHTS_POLL
        } else {
            Duration::ZERO
        };
        let t = Instant::now();
        let newest = match weights.wait_newer(seen, wait, cancel) {
            Ok(w) => w,
            Err(RuntimeError::Cancelled) => break,
            Err(e) => return Err(e.into()),
        };
        report.waiting_s += t.elapsed().as_secs_f64();
        match newest {
            Some(w) => {
                current = Some((w.version, rollout.load(&w)?));
                report.loads += 1;
            }
            // This version has flown its round: wait for the next.
            None if pace == Pace::EachVersion => continue,
            None => {}
        }
        let Some((version, nets)) = current.as_ref() else {
            continue;
        };
        let t = Instant::now();
        let batch = rollout.fly(nets, *version, round)?;
        report.flying_s += t.elapsed().as_secs_f64();
        let t = Instant::now();
        match samples.send(batch, cancel) {
            Ok(()) => {}
            Err(RuntimeError::Cancelled) => break,
            Err(e) => return Err(e.into()),
        }
        report.waiting_s += t.elapsed().as_secs_f64();
        report.versions.push(*version);
        report.rounds += 1;
        round += 1;
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use super::super::samples::LocalSamples;
    use super::super::weights::LocalWeights;
    use super::*;

    /// A rollout whose "networks" are the published byte and whose batch carries it.
    struct Echo;

    impl Rollout for Echo {
        type Networks = u8;
        type Error = RuntimeError;
        fn load(&mut self, w: &Weights) -> Result<u8, RuntimeError> {
            Ok(w.part("net").map_or(0, |b| b[0]))
        }
        fn fly(
            &mut self,
            nets: &u8,
            version: u64,
            round: u64,
        ) -> Result<SampleBatch, RuntimeError> {
            std::thread::sleep(Duration::from_millis(1));
            Ok(SampleBatch {
                worker: "echo".into(),
                round,
                weights_version: version,
                header: Vec::new(),
                payload: vec![*nets],
            })
        }
    }

    fn publication(version: u64) -> Weights {
        Weights {
            version,
            step: version,
            parts: vec![("net".into(), Arc::new(vec![version as u8]))],
        }
    }

    /// While the learner publishes and consumes, the worker flies every round with weights no
    /// older than the ones before, numbers its rounds from `first_round`, and stops on cancel.
    #[test]
    fn flies_the_newest_weights_in_order_and_stops_on_cancel() -> Result<(), RuntimeError> {
        let weights = Arc::new(LocalWeights::new());
        let samples = Arc::new(LocalSamples::new(3));
        let cancel = Cancel::new();
        let worker = {
            let (w, s, c) = (weights.clone(), samples.clone(), cancel.clone());
            std::thread::spawn(move || {
                run_rollout_worker(&mut Echo, w.as_ref(), s.as_ref(), &c, 5, Pace::Newest)
            })
        };
        let mut got = Vec::new();
        for v in 1..=30u64 {
            weights.publish(publication(v))?;
            if let Some(b) = samples.recv_timeout(Duration::from_secs(10))? {
                got.push(b);
            }
        }
        cancel.cancel();
        let report = worker
            .join()
            .map_err(|_| RuntimeError::Poisoned("worker"))??;
        got.extend(samples.drain()?);
        let rounds: Vec<u64> = got.iter().map(|b| b.round).collect();
        assert_eq!(rounds, (5..5 + got.len() as u64).collect::<Vec<_>>());
        assert!(
            got.windows(2)
                .all(|p| p[0].weights_version <= p[1].weights_version)
        );
        assert!(
            got.iter()
                .all(|b| b.payload == vec![b.weights_version as u8])
        );
        assert!(report.versions.windows(2).all(|p| p[0] <= p[1]));
        assert!(report.rounds >= got.len() as u64);
        assert!(report.loads >= 2 && report.loads <= 30, "{report:?}");
        Ok(())
    }

    /// Paced by version, the worker flies each publication exactly once, in order, however
    /// long the learner takes between them, and waits (cancellably) for the next.
    #[test]
    fn each_version_flies_exactly_one_round() -> Result<(), RuntimeError> {
        let weights = Arc::new(LocalWeights::new());
        let samples = Arc::new(LocalSamples::new(2));
        let cancel = Cancel::new();
        let worker = {
            let (w, s, c) = (weights.clone(), samples.clone(), cancel.clone());
            std::thread::spawn(move || {
                run_rollout_worker(&mut Echo, w.as_ref(), s.as_ref(), &c, 0, Pace::EachVersion)
            })
        };
        let mut got = Vec::new();
        for v in 0..6u64 {
            weights.publish(publication(v))?;
            // The round of this version, then a pause in which the worker must not fly again.
            let b = samples.recv_timeout(Duration::from_secs(10))?;
            got.extend(b);
            std::thread::sleep(Duration::from_millis(20));
            assert!(samples.is_empty()?, "flew twice with version {v}");
        }
        cancel.cancel();
        let report = worker
            .join()
            .map_err(|_| RuntimeError::Poisoned("worker"))??;
        let flown: Vec<(u64, u64)> = got.iter().map(|b| (b.round, b.weights_version)).collect();
        assert_eq!(flown, (0..6).map(|v| (v, v)).collect::<Vec<_>>());
        assert_eq!(report.versions, (0..6).collect::<Vec<_>>());
        Ok(())
    }

    #[test]
    fn a_worker_without_weights_stops_on_cancel() -> Result<(), RuntimeError> {
        let weights = LocalWeights::new();
        let samples = LocalSamples::new(1);
        let cancel = Cancel::new();
        let c = cancel.clone();
        let t = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(60));
            c.cancel();
        });
        let report = run_rollout_worker(&mut Echo, &weights, &samples, &cancel, 0, Pace::Newest)?;
        let _ = t.join();
        assert_eq!(report.rounds, 0);
        assert!(samples.is_empty()?);
        Ok(())
    }
}
