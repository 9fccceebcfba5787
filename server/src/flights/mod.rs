//! Live flights: a finished PVN2 job's policy flying one instruction in one layout, or an
//! orchard job's student approaching the fruit of one episode, while clients watch
//! (`/v1/flights`). Each flight runs on its own thread ([`runner`]), paced to
//! real time unless asked otherwise, and appends its events (one per decision, then the
//! summary) to an in-memory list that event streams replay and follow. At most
//! `max_flights` fly at once; a finished flight's record and MCAP log stay in
//! `<data>/flights/`. The networks of the last few flown jobs and a warm renderer are kept, so
//! a flight's first event follows its request within a second.

pub mod layouts;
pub mod request;
pub mod runner;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};

use aviary_learners::orchard::OrchardTrainConfig;
use aviary_learners::orchard::policy::Networks as OrchardNetworks;
use aviary_learners::pvn::config::Pvn2TrainConfig;
use aviary_learners::pvn::policy::Pvn2Networks;
use aviary_proto::flights::{Flight, FlightEvent};
use aviary_sim::render::Renderer;
use tokio::sync::watch;

/// Finished flights kept in memory (older ones are read back from their record on disk).
const KEPT_IN_MEMORY: usize = 64;

/// Networks of this many (job, checkpoint) pairs stay loaded.
const CACHED_POLICIES: usize = 2;

/// Locks `m`, going on with the data if a panicking thread poisoned it (every value here is
/// replaced whole, so none is ever half-written).
fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// A trained policy as a flight loads it: the run's config and its networks.
pub enum LoadedPolicy {
    /// A PVN2 job's.
    Pvn2 {
        /// The training run's config (vision, stop threshold).
        cfg: Box<Pvn2TrainConfig>,
        /// The networks.
        nets: Box<Pvn2Networks>,
    },
    /// An orchard job's.
    Orchard {
        /// The training run's config (vision, the closed-loop failsafes).
        cfg: Box<OrchardTrainConfig>,
        /// The U-Net and the student.
        nets: Box<OrchardNetworks>,
    },
}

/// One flight: its record, its events so far, and what stops it.
pub struct LiveFlight {
    meta: Mutex<Flight>,
    events: Mutex<Vec<Arc<str>>>,
    tick: watch::Sender<usize>,
    cancel: AtomicBool,
    ended: AtomicBool,
    watchers: AtomicUsize,
}

impl LiveFlight {
    fn new(meta: Flight) -> Arc<Self> {
        Arc::new(Self {
            meta: Mutex::new(meta),
            events: Mutex::new(Vec::new()),
            tick: watch::channel(0).0,
            cancel: AtomicBool::new(false),
            ended: AtomicBool::new(false),
            watchers: AtomicUsize::new(0),
        })
    }

    /// The flight's record now.
    pub fn flight(&self) -> Flight {
        lock(&self.meta).clone()
    }

    /// Changes the record.
    pub fn update(&self, f: impl FnOnce(&mut Flight)) {
        f(&mut lock(&self.meta));
    }

    /// Appends the flight's last event (its summary or error): streams end after it.
    pub fn push_last(&self, event: &FlightEvent) {
        self.append(event, true);
    }

    /// Whether the last event has been pushed.
    pub fn events_ended(&self) -> bool {
        self.ended.load(Ordering::Acquire)
    }

    /// Appends an event (JSON) and wakes the streams.
    pub fn push(&self, event: &FlightEvent) {
        self.append(event, false);
    }

    fn append(&self, event: &FlightEvent, last: bool) {
        let json: Arc<str> = serde_json::to_string(event)
            .unwrap_or_else(|e| format!("{{\"type\":\"error\",\"message\":\"{e}\"}}"))
            .into();
        let n = {
            let mut events = lock(&self.events);
            events.push(json);
            // Set after the event is in: a stream that sees `ended` also sees the event.
            if last {
                self.ended.store(true, Ordering::Release);
            }
            events.len()
        };
        self.tick.send_replace(n);
    }

    /// Events from number `from` on (0-based), as JSON.
    pub fn events_from(&self, from: usize) -> Vec<Arc<str>> {
        lock(&self.events)
            .get(from..)
            .map(<[_]>::to_vec)
            .unwrap_or_default()
    }

    /// Events pushed so far.
    pub fn event_count(&self) -> usize {
        lock(&self.events).len()
    }

    /// A receiver that changes with every event.
    pub fn subscribe(&self) -> watch::Receiver<usize> {
        self.tick.subscribe()
    }

    /// Asks the flight to stop at its next decision.
    pub fn cancel(&self) {
        self.cancel.store(true, Ordering::Relaxed);
    }

    /// Whether it was asked to stop.
    pub fn cancelled(&self) -> bool {
        self.cancel.load(Ordering::Relaxed)
    }

    /// Whether it has ended.
    pub fn is_terminal(&self) -> bool {
        lock(&self.meta).state.is_terminal()
    }

    /// Registers a watcher (an open event stream); when the last watcher of a running flight
    /// goes, the flight stops: nobody is left to watch it.
    pub fn watch(self: &Arc<Self>) -> WatchGuard {
        self.watchers.fetch_add(1, Ordering::Relaxed);
        WatchGuard(self.clone())
    }
}

/// An open event stream of a flight (see [`LiveFlight::watch`]).
pub struct WatchGuard(Arc<LiveFlight>);

impl Drop for WatchGuard {
    fn drop(&mut self) {
        if self.0.watchers.fetch_sub(1, Ordering::Relaxed) == 1 && !self.0.is_terminal() {
            self.0.cancel();
        }
    }
}

/// The flights of a server.
pub struct Flights {
    dir: PathBuf,
    limit: usize,
    next: AtomicU64,
    live: Mutex<BTreeMap<String, Arc<LiveFlight>>>,
    renderers: Mutex<Vec<Renderer>>,
    policies: Mutex<Vec<(String, Arc<LoadedPolicy>)>>,
}

/// Why a flight could not start.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    /// `limit` flights are flying already.
    #[error("{limit} flights are flying already (the server's --max-flights); retry when one ends")]
    Busy {
        /// The limit.
        limit: usize,
    },
}

impl Flights {
    /// The flights of a server whose data directory is `data_dir`, at most `limit` at once.
    pub fn new(data_dir: &Path, limit: usize) -> Arc<Self> {
        let dir = data_dir.join("flights");
        // Ids go on after the newest saved flight.
        let first = std::fs::read_dir(&dir)
            .map(|rd| {
                rd.flatten()
                    .filter_map(|e| {
                        let name = e.file_name().to_str()?.to_string();
                        name.strip_prefix("flight-")?
                            .split('.')
                            .next()?
                            .parse::<u64>()
                            .ok()
                    })
                    .max()
                    .unwrap_or(0)
            })
            .unwrap_or(0);
        Arc::new(Self {
            dir,
            limit: limit.max(1),
            next: AtomicU64::new(first),
            live: Mutex::new(BTreeMap::new()),
            renderers: Mutex::new(Vec::new()),
            policies: Mutex::new(Vec::new()),
        })
    }

    /// Creates one renderer in the background, so the first flight finds it warm (opening the
    /// graphics device takes most of a second on a CPU).
    pub fn warm_up(self: &Arc<Self>) {
        let me = self.clone();
        std::thread::spawn(move || {
            if let Ok(r) = Renderer::new() {
                me.give_back_renderer(r);
            }
        });
    }

    /// Where finished flights' records and logs live.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The most flights at once.
    pub fn limit(&self) -> usize {
        self.limit
    }

    /// Flights flying now.
    pub fn running(&self) -> usize {
        lock(&self.live)
            .values()
            .filter(|f| !f.is_terminal())
            .count()
    }

    /// Registers a new flight for `meta` (its id is set here), unless the limit is reached.
    pub fn admit(&self, mut meta: Flight) -> Result<Arc<LiveFlight>, StartError> {
        let mut live = lock(&self.live);
        if live.values().filter(|f| !f.is_terminal()).count() >= self.limit {
            return Err(StartError::Busy { limit: self.limit });
        }
        let mut n = self.next.fetch_add(1, Ordering::Relaxed) + 1;
        while live.contains_key(&flight_id(n)) || self.record_path(&flight_id(n)).exists() {
            n = self.next.fetch_add(1, Ordering::Relaxed) + 1;
        }
        meta.id = flight_id(n);
        let flight = LiveFlight::new(meta.clone());
        live.insert(meta.id, flight.clone());
        // Forget the oldest finished flights beyond the memory budget (their records stay).
        let finished: Vec<String> = live
            .iter()
            .filter(|(_, f)| f.is_terminal())
            .map(|(k, _)| k.clone())
            .collect();
        for k in finished
            .iter()
            .take(finished.len().saturating_sub(KEPT_IN_MEMORY))
        {
            live.remove(k);
        }
        Ok(flight)
    }

    /// The flight `id` in memory (running or recently finished).
    pub fn live(&self, id: &str) -> Option<Arc<LiveFlight>> {
        lock(&self.live).get(id).cloned()
    }

    /// The record of flight `id`: from memory, or as saved when it ended.
    pub fn get(&self, id: &str) -> Option<Flight> {
        if let Some(f) = self.live(id) {
            return Some(f.flight());
        }
        if !valid_id(id) {
            return None;
        }
        let text = std::fs::read_to_string(self.record_path(id)).ok()?;
        serde_json::from_str(&text).ok()
    }

    /// Every flight in memory, newest first.
    pub fn list(&self) -> Vec<Flight> {
        let mut v: Vec<Flight> = lock(&self.live).values().map(|f| f.flight()).collect();
        v.sort_by(|a, b| b.created_ms.cmp(&a.created_ms).then(b.id.cmp(&a.id)));
        v
    }

    /// The saved record of flight `id`.
    pub fn record_path(&self, id: &str) -> PathBuf {
        self.dir.join(format!("{id}.json"))
    }

    /// The MCAP log of flight `id` (written when it ends).
    pub fn log_path(&self, id: &str) -> PathBuf {
        self.dir.join(format!("{id}.mcap"))
    }

    /// A warm renderer, or a new one.
    pub fn take_renderer(&self) -> Result<Renderer, aviary_sim::render::RenderError> {
        match lock(&self.renderers).pop() {
            Some(r) => Ok(r),
            None => Renderer::new(),
        }
    }

    /// Keeps a renderer for the next flight (at most one per flight slot).
    pub fn give_back_renderer(&self, r: Renderer) {
        let mut pool = lock(&self.renderers);
        if pool.len() < self.limit {
            pool.push(r);
        }
    }

    /// The cached policy under `key`, or the one `load` makes (then cached).
    pub fn policy<E>(
        &self,
        key: &str,
        load: impl FnOnce() -> Result<LoadedPolicy, E>,
    ) -> Result<Arc<LoadedPolicy>, E> {
        if let Some((_, p)) = lock(&self.policies).iter().find(|(k, _)| k == key) {
            return Ok(p.clone());
        }
        let p = Arc::new(load()?);
        let mut cache = lock(&self.policies);
        cache.retain(|(k, _)| k != key);
        cache.push((key.to_string(), p.clone()));
        let extra = cache.len().saturating_sub(CACHED_POLICIES);
        cache.drain(..extra);
        Ok(p)
    }

    /// Forgets cached policies of job `job` (it was deleted).
    pub fn forget_job(&self, job: &str) {
        lock(&self.policies).retain(|(k, _)| k.split('/').next() != Some(job));
    }
}

/// The id of the `n`-th flight.
fn flight_id(n: u64) -> String {
    format!("flight-{n:06}")
}

/// Whether `id` could be a flight id (so it is safe in a file name).
pub fn valid_id(id: &str) -> bool {
    id.strip_prefix("flight-")
        .is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
}

/// Saves `flight`'s record (atomically: a crash leaves the old one or none).
pub fn save_record(flights: &Flights, flight: &Flight) -> std::io::Result<()> {
    std::fs::create_dir_all(flights.dir())?;
    crate::storage::write_atomic(
        &flights.record_path(&flight.id),
        &serde_json::to_vec_pretty(flight).unwrap_or_default(),
    )
}
