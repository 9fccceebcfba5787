//! The thread of one flight: loads (or finds cached) the job's networks, flies the plan (a
//! PVN2 instruction or an orchard episode) with a watcher that turns each decision into an
//! event and paces the flight, then writes the summary, the record and the MCAP log.

use std::io::Cursor;
use std::sync::Arc;
use std::time::{Duration, Instant};

use aviary_learners::orchard::OrchardTrainConfig;
use aviary_learners::orchard::live_flight::{
    OrchardDecision, OrchardFlightPlan, fly_watched as fly_orchard, rule_name,
};
use aviary_learners::orchard::policy::{Networks as OrchardNetworks, StudentPolicy};
use aviary_learners::pvn::config::Pvn2TrainConfig;
use aviary_learners::pvn::live_flight::{
    Decision, FlightPlan, FlownFlight, Watch, ending, fly_watched, named_landmarks,
};
use aviary_learners::pvn::policy::{Pvn2Networks, Pvn2Policy, VisitationTrace};
use aviary_learners::runs::pvn2::load_networks_at;
use aviary_proto::Action;
use aviary_proto::flights::{
    Flight, FlightAction, FlightDecision, FlightEvent, FlightSpeed, FlightState, FlightSummary,
    FlightVisitation, NamedLandmark,
};
use aviary_sim::episode::vision::VisionConfig;
use aviary_sim::episode::{Command, Episode};
use aviary_sim::render::{Frame, Renderer, Scene};

use super::request::{CheckedRequest, FlightTask};
use super::{Flights, LiveFlight, LoadedPolicy, save_record};
use crate::episode_log::{LogExtras, LoggedFrame, map_layers, write_mcap_with_extras};
use crate::jobs::Hub;

/// How often a paced flight looks for a cancel while it waits, milliseconds.
const CANCEL_POLL_MS: u64 = 50;

/// Why a flight failed.
#[derive(Debug, thiserror::Error)]
pub enum FlightError {
    /// Loading the networks or flying failed.
    #[error(transparent)]
    Learn(#[from] aviary_learners::LearnError),
    /// The renderer could not be opened.
    #[error(transparent)]
    Render(#[from] aviary_sim::render::RenderError),
    /// The object database could not be read.
    #[error("the object database: {0}")]
    Objects(String),
    /// The log could not be written.
    #[error(transparent)]
    Log(#[from] crate::episode_log::EpisodeLogError),
    /// The cached networks are of another task than the flight (a job replaced under its id).
    #[error("the job's networks are not of the flight's task")]
    Mismatch,
}

/// Starts flight `flight` of `checked` on its own thread.
pub fn spawn(
    hub: Arc<Hub>,
    flights: Arc<Flights>,
    flight: Arc<LiveFlight>,
    checked: CheckedRequest,
) {
    std::thread::spawn(move || {
        let outcome = run(&hub, &flights, &flight, &checked);
        let meta = flight.flight();
        match outcome {
            Ok((state, summary)) => {
                flight.update(|f| {
                    f.state = state;
                    f.summary = Some(summary.clone());
                });
                flight.push_last(&FlightEvent::Summary { state, summary });
            }
            Err(e) => {
                tracing::warn!(flight = %meta.id, error = %e, "flight failed");
                flight.update(|f| {
                    f.state = FlightState::Failed;
                    f.error = Some(e.to_string());
                });
                flight.push_last(&FlightEvent::Error {
                    message: e.to_string(),
                });
            }
        }
        if let Err(e) = save_record(&flights, &flight.flight()) {
            tracing::warn!(flight = %meta.id, error = %e, "saving the flight's record failed");
        }
    });
}

/// The networks of `checked`'s job (cached by job and checkpoint).
fn policy(
    hub: &Hub,
    flights: &Flights,
    checked: &CheckedRequest,
    device: &aviary_learners::device::Device,
) -> Result<Arc<LoadedPolicy>, FlightError> {
    let key = format!("{}/{}", checked.meta.job, checked.meta.checkpoint);
    flights.policy(&key, || match &checked.task {
        FlightTask::Orchard { .. } => {
            let (cfg, nets, _) =
                aviary_learners::orchard::pipeline::load_networks(&checked.run_dir, device)?;
            Ok(LoadedPolicy::Orchard {
                cfg: Box::new(cfg),
                nets: Box::new(nets),
            })
        }
        FlightTask::Pvn2 { stage1, .. } => {
            let cfg = aviary_learners::runs::pvn2::read_config(&checked.run_dir)?;
            let db = if cfg.grounding == aviary_learners::pvn::few_shot::Pvn2Grounding::FewShot {
                Some(
                    hub.objects
                        .snapshot(&hub.store)
                        .map_err(|e| FlightError::Objects(e.to_string()))?,
                )
            } else {
                None
            };
            let (cfg, nets) =
                load_networks_at(&checked.run_dir, stage1.as_deref(), db.as_ref(), device)?;
            Ok(LoadedPolicy::Pvn2 {
                cfg: Box::new(cfg),
                nets: Box::new(nets),
            })
        }
    })
}

/// What every flight does at each decision, whatever its task: ends it at the action limit
/// or a cancel, keeps real time, logs the frame and sends the decision's event.
struct Recorder<'a> {
    flight: &'a LiveFlight,
    meta: &'a Flight,
    vision: &'a VisionConfig,
    t0: Instant,
    frames: Vec<LoggedFrame>,
    scene: Option<Scene>,
    hit_limit: bool,
}

impl<'a> Recorder<'a> {
    fn new(flight: &'a LiveFlight, meta: &'a Flight, vision: &'a VisionConfig) -> Self {
        Self {
            flight,
            meta,
            vision,
            t0: Instant::now(),
            frames: Vec::new(),
            scene: None,
            hit_limit: false,
        }
    }

    /// Decision `index` of `episode`, which saw `frame`; `event` makes its event.
    fn decide(
        &mut self,
        index: usize,
        episode: &Episode,
        frame: &Frame,
        event: impl FnOnce() -> FlightDecision,
    ) -> Watch {
        if index as u32 >= self.meta.max_actions {
            self.hit_limit = true;
            return Watch::Stop;
        }
        if self.meta.speed == FlightSpeed::RealTime
            && !wait_until(self.flight, self.t0, episode.time())
        {
            return Watch::Stop;
        }
        if self.flight.cancelled() {
            return Watch::Stop;
        }
        let vision = self.vision;
        let scene = self.scene.get_or_insert_with(|| {
            Scene::new(
                episode.task().world(),
                episode.spec().seed,
                &vision.randomisation,
            )
        });
        self.frames
            .push(LoggedFrame::from_frame(episode.time(), frame, scene));
        self.flight.push(&FlightEvent::Decision(event()));
        Watch::Continue
    }
}

/// Writes a flight's MCAP log.
fn write_log(
    flights: &Flights,
    id: &str,
    episode: &Episode,
    recorder: &Recorder<'_>,
    extras: &LogExtras,
) -> Result<(), FlightError> {
    std::fs::create_dir_all(flights.dir()).map_err(|source| {
        crate::episode_log::EpisodeLogError::Io {
            path: flights.dir().display().to_string(),
            source,
        }
    })?;
    write_mcap_with_extras(
        &episode.record(),
        &recorder.frames,
        recorder.vision,
        extras,
        &flights.log_path(id),
    )?;
    Ok(())
}

fn run(
    hub: &Hub,
    flights: &Flights,
    flight: &LiveFlight,
    checked: &CheckedRequest,
) -> Result<(FlightState, FlightSummary), FlightError> {
    let device = aviary_learners::device::Device::flex();
    let loaded = policy(hub, flights, checked, &device)?;
    let mut renderer = flights.take_renderer()?;
    let ctx = Flying {
        flights,
        flight,
        checked,
        renderer: &mut renderer,
        device,
    };
    let flown = match (&checked.task, loaded.as_ref()) {
        (FlightTask::Pvn2 { plan, .. }, LoadedPolicy::Pvn2 { cfg, nets }) => {
            run_pvn2(ctx, plan, cfg, nets)
        }
        (FlightTask::Orchard { plan }, LoadedPolicy::Orchard { cfg, nets }) => {
            run_orchard(ctx, plan, cfg, nets)
        }
        _ => Err(FlightError::Mismatch),
    };
    flights.give_back_renderer(renderer);
    flown
}

/// What either task's flight loop flies with: the server's flights, this flight, its checked
/// request, a renderer and the learner device.
struct Flying<'a> {
    flights: &'a Flights,
    flight: &'a LiveFlight,
    checked: &'a CheckedRequest,
    renderer: &'a mut Renderer,
    device: aviary_learners::device::Device,
}

/// Flies a PVN2 flight.
fn run_pvn2(
    ctx: Flying<'_>,
    plan: &FlightPlan,
    cfg: &Pvn2TrainConfig,
    nets: &Pvn2Networks,
) -> Result<(FlightState, FlightSummary), FlightError> {
    let Flying {
        flights,
        flight,
        checked,
        renderer,
        device,
    } = ctx;
    let id = flight.flight().id;
    let mut policy = Pvn2Policy::new(
        nets.clone(),
        cfg.vision.clone(),
        cfg.policy.stop_threshold,
        device,
        1,
        true,
    );
    let mut recorder = Recorder::new(flight, &checked.meta, &cfg.vision);
    let mut watch = |d: &Decision<'_>| -> Watch {
        recorder.decide(d.index, d.episode, d.frame, || decision_event(d))
    };
    let flown = fly_watched(renderer, plan, &cfg.vision, &mut policy, &mut watch)?;
    let hit_limit = recorder.hit_limit;
    let cancelled = flown.cancelled && !hit_limit;
    let summary = summary(
        plan,
        &flown,
        &policy,
        recorder.frames.len(),
        cancelled,
        hit_limit,
    );
    let extras = LogExtras {
        layers: policy
            .trace(0)
            .map(map_layers::visitation_layers)
            .unwrap_or_default(),
        ..LogExtras::default()
    };
    write_log(flights, &id, &flown.episode, &recorder, &extras)?;
    Ok((state_of(cancelled), summary))
}

/// Flies an orchard flight.
fn run_orchard(
    ctx: Flying<'_>,
    plan: &OrchardFlightPlan,
    cfg: &OrchardTrainConfig,
    nets: &OrchardNetworks,
) -> Result<(FlightState, FlightSummary), FlightError> {
    let Flying {
        flights,
        flight,
        checked,
        renderer,
        device,
    } = ctx;
    let id = flight.flight().id;
    let mut policy = StudentPolicy::new(nets.clone(), cfg.policy.clone(), device, 1);
    let mut recorder = Recorder::new(flight, &checked.meta, &cfg.vision);
    let mut watch = |d: &OrchardDecision<'_>| -> Watch {
        recorder.decide(d.index, d.episode, d.frame, || orchard_decision_event(d))
    };
    let flown = fly_orchard(renderer, plan, &cfg.vision, &mut policy, &mut watch)?;
    let hit_limit = recorder.hit_limit;
    let cancelled = flown.cancelled && !hit_limit;
    let s = flown.episode.summary();
    let scored = s.goal.is_some() && !cancelled && !hit_limit;
    let summary = FlightSummary {
        ended: if hit_limit {
            "timed-out".to_string()
        } else {
            flown.ending().to_string()
        },
        decisions: recorder.frames.len(),
        sim_time_s: s.sim_time_s,
        final_pose: s.final_pose,
        path_length_m: s.path_length_m,
        landmarks: Vec::new(),
        unknown_words: Vec::new(),
        success: scored.then_some(s.success),
        emd_m: None,
        stop_distance_m: None,
        fruit_distance_m: s.goal_distance_m,
        fruit_seen: Some(flown.watched.fruit_shown),
    };
    write_log(
        flights,
        &id,
        &flown.episode,
        &recorder,
        &LogExtras::default(),
    )?;
    Ok((state_of(cancelled), summary))
}

fn state_of(cancelled: bool) -> FlightState {
    if cancelled {
        FlightState::Cancelled
    } else {
        FlightState::Finished
    }
}

/// Waits until `sim_t` seconds of wall time have passed since `t0`; false when the flight was
/// cancelled meanwhile.
fn wait_until(flight: &LiveFlight, t0: Instant, sim_t: f64) -> bool {
    let due = t0 + Duration::from_secs_f64(sim_t.max(0.0));
    loop {
        if flight.cancelled() {
            return false;
        }
        let now = Instant::now();
        if now >= due {
            return true;
        }
        std::thread::sleep((due - now).min(Duration::from_millis(CANCEL_POLL_MS)));
    }
}

/// A decision as its event.
fn decision_event(d: &Decision<'_>) -> FlightDecision {
    FlightDecision {
        index: d.index,
        t: d.episode.time(),
        pose: d.episode.pose(),
        action: FlightAction {
            v: d.command.v_forward,
            w: d.command.yaw_rate,
            p_stop: d.p_stop,
            stop: d.command.stop,
            waypoints: None,
            waypoint_period_s: None,
            mode: None,
        },
        frame_png: png_base64(d.frame),
        visitation: d.trace.and_then(visitation),
        mask_png: None,
    }
}

/// An orchard decision as its event: the waypoints, the rule that chose them, the frame and
/// the U-Net's mask.
fn orchard_decision_event(d: &OrchardDecision<'_>) -> FlightDecision {
    let (v, w, waypoints, period) = match d.command {
        Command::Action(Action::Waypoints {
            increments,
            period_s,
        }) => {
            let first = increments.first().copied().unwrap_or_default();
            let rate = |x: f64| if *period_s > 0.0 { x / period_s } else { 0.0 };
            (
                rate(first.dx),
                rate(first.dyaw),
                increments
                    .iter()
                    .map(|i| [i.dx, i.dy, i.dz, i.dyaw])
                    .collect(),
                Some(*period_s),
            )
        }
        Command::Action(Action::Velocity(c)) => (c.v_forward, c.yaw_rate, Vec::new(), None),
        _ => (0.0, 0.0, Vec::new(), None),
    };
    FlightDecision {
        index: d.index,
        t: d.episode.time(),
        pose: d.episode.pose(),
        action: FlightAction {
            v,
            w,
            p_stop: 0.0,
            stop: false,
            waypoints: Some(waypoints),
            waypoint_period_s: period,
            mode: Some(rule_name(d.rule).to_string()),
        },
        frame_png: png_base64(d.frame),
        visitation: None,
        mask_png: mask_png_base64(d.mask, d.frame.width, d.frame.height),
    }
}

/// A fruit mask (non-zero: fruit) as a base64 greyscale PNG, fruit white; `None` when it is
/// not `width` x `height`.
fn mask_png_base64(mask: &[u8], width: u32, height: u32) -> Option<String> {
    use base64::Engine;
    let pixels: Vec<u8> = mask.iter().map(|&m| if m != 0 { 255 } else { 0 }).collect();
    let image = image::GrayImage::from_raw(width, height, pixels)?;
    let mut png = Vec::new();
    image
        .write_to(&mut Cursor::new(&mut png), image::ImageFormat::Png)
        .ok()?;
    Some(base64::engine::general_purpose::STANDARD.encode(png))
}

/// The newest step of `trace` as an event's visitation.
fn visitation(trace: &VisitationTrace) -> Option<FlightVisitation> {
    let v = trace.steps.last()?;
    Some(FlightVisitation {
        cells: trace.cells,
        origin: trace.origin,
        side_m: trace.side_m,
        trajectory: v.trajectory.clone(),
        goal: v.goal.clone(),
        outside: v.outside,
    })
}

/// The frame's RGB as a base64 PNG.
pub fn png_base64(frame: &Frame) -> String {
    use base64::Engine;
    let mut png = Vec::new();
    let image = frame.rgb_image();
    if image
        .write_to(&mut Cursor::new(&mut png), image::ImageFormat::Png)
        .is_err()
    {
        return String::new();
    }
    base64::engine::general_purpose::STANDARD.encode(png)
}

fn summary(
    plan: &FlightPlan,
    flown: &FlownFlight,
    policy: &Pvn2Policy,
    decisions: usize,
    cancelled: bool,
    hit_limit: bool,
) -> FlightSummary {
    let ep = &flown.episode;
    let s = ep.summary();
    let ended = if hit_limit {
        "timed-out"
    } else {
        ending(ep, cancelled)
    };
    FlightSummary {
        ended: ended.to_string(),
        decisions,
        sim_time_s: s.sim_time_s,
        final_pose: s.final_pose,
        path_length_m: s.path_length_m,
        landmarks: named_landmarks(ep, &plan.record.text)
            .into_iter()
            .map(|(name, distance_m)| NamedLandmark { name, distance_m })
            .collect(),
        unknown_words: policy.networks().vocab.unknown_words(&plan.record.text),
        success: flown.result.as_ref().map(|r| r.metrics.success),
        emd_m: flown.result.as_ref().map(|r| r.metrics.emd),
        stop_distance_m: flown.result.as_ref().map(|r| r.metrics.stop_distance),
        fruit_distance_m: None,
        fruit_seen: None,
    }
}
