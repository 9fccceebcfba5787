//! The thread of one flight: loads (or finds cached) the job's networks, flies the plan with
//! a watcher that turns each decision into an event and paces the flight, then writes the
//! summary, the record and the MCAP log.

use std::io::Cursor;
use std::sync::Arc;
use std::time::{Duration, Instant};

use aviary_learners::pvn::live_flight::{
    Decision, FlightPlan, FlownFlight, Watch, ending, fly_watched, named_landmarks,
};
use aviary_learners::pvn::policy::{Pvn2Policy, VisitationTrace};
use aviary_learners::runs::pvn2::load_networks_at;
use aviary_proto::flights::{
    FlightAction, FlightDecision, FlightEvent, FlightSpeed, FlightState, FlightSummary,
    FlightVisitation, NamedLandmark,
};
use aviary_sim::render::{Frame, Scene};

use super::request::CheckedRequest;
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
    flights.policy(&key, || {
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
        let (cfg, nets) = load_networks_at(
            &checked.run_dir,
            checked.stage1.as_deref(),
            db.as_ref(),
            device,
        )?;
        Ok(LoadedPolicy { cfg, nets })
    })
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
    let meta = checked.meta.clone();
    let id = flight.flight().id;
    let mut policy = Pvn2Policy::new(
        loaded.nets.clone(),
        loaded.cfg.vision.clone(),
        loaded.cfg.policy.stop_threshold,
        device,
        1,
        true,
    );
    let mut frames: Vec<LoggedFrame> = Vec::new();
    let mut scene: Option<Scene> = None;
    let mut hit_limit = false;
    let t0 = Instant::now();
    let vision = loaded.cfg.vision.clone();
    let mut watch = |d: &Decision<'_>| -> Watch {
        if d.index as u32 >= meta.max_actions {
            hit_limit = true;
            return Watch::Stop;
        }
        if meta.speed == FlightSpeed::RealTime && !wait_until(flight, t0, d.episode.time()) {
            return Watch::Stop;
        }
        if flight.cancelled() {
            return Watch::Stop;
        }
        let scene = scene.get_or_insert_with(|| {
            Scene::new(
                d.episode.task().world(),
                d.episode.spec().seed,
                &vision.randomisation,
            )
        });
        frames.push(LoggedFrame::from_frame(d.episode.time(), d.frame, scene));
        flight.push(&FlightEvent::Decision(decision_event(d)));
        Watch::Continue
    };
    let flown = fly_watched(
        &mut renderer,
        &checked.plan,
        &vision,
        &mut policy,
        &mut watch,
    );
    flights.give_back_renderer(renderer);
    let flown = flown?;
    let cancelled = flown.cancelled && !hit_limit;
    let summary = summary(
        &checked.plan,
        &flown,
        &policy,
        frames.len(),
        cancelled,
        hit_limit,
    );
    let state = if cancelled {
        FlightState::Cancelled
    } else {
        FlightState::Finished
    };
    let extras = LogExtras {
        layers: policy
            .trace(0)
            .map(map_layers::visitation_layers)
            .unwrap_or_default(),
        ..LogExtras::default()
    };
    std::fs::create_dir_all(flights.dir()).map_err(|source| {
        crate::episode_log::EpisodeLogError::Io {
            path: flights.dir().display().to_string(),
            source,
        }
    })?;
    write_mcap_with_extras(
        &flown.episode.record(),
        &frames,
        &vision,
        &extras,
        &flights.log_path(&id),
    )?;
    Ok((state, summary))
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
        },
        frame_png: png_base64(d.frame),
        visitation: d.trace.and_then(visitation),
    }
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
    }
}
