//! A flight request checked against the server: the job is a finished PVN2 or orchard
//! policy; for PVN2 the checkpoint is one of its Stage 1 checkpoints and the instruction and
//! the start pose are ones a flight can fly, for orchard the request names a scenario and a
//! seed and nothing of PVN2's. Everything here runs before a flight is admitted, so bad input
//! starts nothing.

use std::path::PathBuf;

use aviary_learners::LearnError;
use aviary_learners::orchard::live_flight::OrchardFlightPlan;
use aviary_learners::pvn::live_flight::{FlightPlan, StartPose};
use aviary_proto::FieldError;
use aviary_proto::flights::{Flight, FlightRequest, FlightSpeed, FlightState, InstructionFrom};
use aviary_proto::jobs::JobState;
use aviary_proto::world::{OrchardConfig, WorldKind};

use crate::jobs::Hub;
use crate::jobs::kinds::orchard::TRAINED_ORCHARD;
use crate::jobs::kinds::pvn2::TRAINED_PVN2;

/// Most decisions a flight may ask for.
pub const MAX_ACTIONS: u32 = 1_000;

/// What the checks found: the flight's record (no id yet), what it flies, and which networks.
pub struct CheckedRequest {
    /// The flight's record, state `running`.
    pub meta: Flight,
    /// The task's episode and networks.
    pub task: FlightTask,
    /// The job's run directory.
    pub run_dir: PathBuf,
}

/// What a flight flies, by task.
pub enum FlightTask {
    /// A PVN2 instruction.
    Pvn2 {
        /// The episode to fly.
        plan: FlightPlan,
        /// The Stage 1 checkpoint directory to fly (`None`: the networks the job finished
        /// with).
        stage1: Option<PathBuf>,
    },
    /// An orchard episode, flown by the job's final networks.
    Orchard {
        /// The episode to fly.
        plan: OrchardFlightPlan,
    },
}

fn field(name: &str, problem: impl Into<String>) -> FieldError {
    FieldError::new(name, problem)
}

fn learn_field(e: LearnError) -> FieldError {
    match e {
        LearnError::Invalid(f) => f,
        other => field("layout_seed", other.to_string()),
    }
}

/// Checks `req` against `hub`'s jobs.
pub fn check(hub: &Hub, req: &FlightRequest, now_ms: u64) -> Result<CheckedRequest, FieldError> {
    let job = hub
        .store
        .job(&req.job)
        .map_err(|e| field("job", format!("reading the job failed: {e}")))?
        .ok_or_else(|| field("job", format!("no job {:?}", req.job)))?;
    let orchard = TRAINED_ORCHARD.contains(&job.kind.as_str());
    if !orchard && !TRAINED_PVN2.contains(&job.kind.as_str()) {
        return Err(field(
            "job",
            format!(
                "{:?} is a {} job; flights fly a trained PVN2 ({}) or orchard policy ({})",
                req.job,
                job.kind,
                TRAINED_PVN2.join(" or "),
                TRAINED_ORCHARD.join(" or ")
            ),
        ));
    }
    if job.state != JobState::Succeeded {
        return Err(field(
            "job",
            format!(
                "{:?} is {}; only a succeeded job has a policy to fly",
                req.job,
                job.state.as_str()
            ),
        ));
    }
    let run_dir = hub.job_dir(&req.job).join("run");
    let max_actions = |horizon: u32| match req.max_actions {
        None => Ok(horizon),
        Some(n) if (1..=MAX_ACTIONS).contains(&n) => Ok(n),
        Some(n) => Err(field(
            "max_actions",
            format!("{n}: must be between 1 and {MAX_ACTIONS}"),
        )),
    };
    if orchard {
        let meta = check_orchard(req, max_actions(orchard_horizon())?, now_ms)?;
        let plan =
            OrchardFlightPlan::new(meta.scenario.unwrap_or_default(), Some(meta.layout_seed));
        return Ok(CheckedRequest {
            meta,
            task: FlightTask::Orchard { plan },
            run_dir,
        });
    }
    for (name, given) in [
        ("scenario", req.scenario.is_some()),
        ("seed", req.seed.is_some()),
    ] {
        if given {
            return Err(field(
                name,
                format!(
                    "orchard flights only; {:?} is a PVN2 job (give layout_seed and an instruction)",
                    req.job
                ),
            ));
        }
    }
    let stage1 = match &req.checkpoint {
        None => None,
        Some(name) => Some(stage1_checkpoint(&run_dir, name)?),
    };
    let world = req.world.unwrap_or(WorldKind::ArenaCage);
    if world == WorldKind::Orchard {
        return Err(field(
            "world",
            "PVN2 flies the arenas: arena-cage or arena-large",
        ));
    }
    let seed = req.layout_seed.unwrap_or(0);
    let from = req.instruction_from.unwrap_or_default();
    let start = req.start.map(|s| StartPose {
        x: s.x,
        y: s.y,
        yaw: s.yaw,
    });
    let plan = match from {
        InstructionFrom::Generated => {
            if req.instruction.is_some() {
                return Err(field(
                    "instruction",
                    "give no instruction with instruction_from \"generated\" (the layout's own is flown)",
                ));
            }
            FlightPlan::generated(world, seed, start)
        }
        InstructionFrom::Typed => {
            let text = req.instruction.as_deref().ok_or_else(|| {
                field(
                    "instruction",
                    "missing: type one, or set instruction_from to \"generated\"",
                )
            })?;
            FlightPlan::typed(world, seed, text, start)
        }
    }
    .map_err(learn_field)?;
    let max_actions = max_actions(horizon(world))?;
    let s = plan.start();
    let meta = Flight {
        id: String::new(),
        job: req.job.clone(),
        checkpoint: req.checkpoint.clone().unwrap_or_else(|| "final".into()),
        state: FlightState::Running,
        world,
        layout_seed: seed,
        scenario: None,
        instruction: plan.record.text.clone(),
        instruction_from: from,
        ground_truth_path: plan.ground_truth.then(|| plan.record.path.clone()),
        start: aviary_proto::flights::StartPose {
            x: s.x,
            y: s.y,
            yaw: s.yaw,
        },
        max_actions,
        speed: req.speed.unwrap_or(FlightSpeed::RealTime),
        created_ms: now_ms,
        summary: None,
        error: None,
    };
    Ok(CheckedRequest {
        meta,
        task: FlightTask::Pvn2 { plan, stage1 },
        run_dir,
    })
}

/// The record of an orchard job's flight: `req` names a scenario and a seed, and none of
/// PVN2's fields.
fn check_orchard(req: &FlightRequest, max_actions: u32, now_ms: u64) -> Result<Flight, FieldError> {
    let pvn2_only = [
        ("checkpoint", req.checkpoint.is_some()),
        ("layout_seed", req.layout_seed.is_some()),
        ("instruction", req.instruction.is_some()),
        ("instruction_from", req.instruction_from.is_some()),
        ("start", req.start.is_some()),
    ];
    if let Some((name, _)) = pvn2_only.iter().find(|(_, given)| *given) {
        let why = if *name == "checkpoint" {
            "an orchard flight flies the job's final networks; leave it out".to_string()
        } else {
            format!(
                "PVN2 flights only; {:?} is an orchard job (give scenario and seed)",
                req.job
            )
        };
        return Err(field(name, why));
    }
    if req.world.is_some_and(|w| w != WorldKind::Orchard) {
        return Err(field(
            "world",
            "an orchard job flies the orchard (leave it out)",
        ));
    }
    let scenario = req.scenario.unwrap_or_default();
    let plan = OrchardFlightPlan::new(scenario, req.seed);
    let start = plan
        .start()
        .map_err(|e| field("seed", format!("building the episode failed: {e}")))?;
    Ok(Flight {
        id: String::new(),
        job: req.job.clone(),
        checkpoint: "final".into(),
        state: FlightState::Running,
        world: WorldKind::Orchard,
        layout_seed: plan.seed,
        scenario: Some(scenario),
        instruction: String::new(),
        instruction_from: InstructionFrom::Typed,
        ground_truth_path: None,
        start: aviary_proto::flights::StartPose {
            x: start.position[0],
            y: start.position[1],
            yaw: start.yaw,
        },
        max_actions,
        speed: req.speed.unwrap_or(FlightSpeed::RealTime),
        created_ms: now_ms,
        summary: None,
        error: None,
    })
}

/// Decisions in an orchard episode's time limit.
fn orchard_horizon() -> u32 {
    let c = OrchardConfig::default();
    (c.time_limit_s / c.action_period_s).ceil() as u32
}

/// The action horizon of `world`'s arenas.
fn horizon(world: WorldKind) -> u32 {
    let c = if world == WorldKind::ArenaLarge {
        aviary_proto::world::ArenaConfig::large()
    } else {
        aviary_proto::world::ArenaConfig::cage()
    };
    c.horizon_actions
}

/// The directory of Stage 1 checkpoint `name` (`stage1-step-N`) of a run.
fn stage1_checkpoint(run_dir: &std::path::Path, name: &str) -> Result<PathBuf, FieldError> {
    let listed = || {
        let mut names: Vec<String> = std::fs::read_dir(run_dir.join("stage1"))
            .map(|rd| {
                rd.flatten()
                    .filter_map(|e| e.file_name().to_str().map(|n| format!("stage1-{n}")))
                    .filter(|n| n.starts_with("stage1-step-"))
                    .collect()
            })
            .unwrap_or_default();
        names.sort();
        if names.is_empty() {
            "the job has none".to_string()
        } else {
            format!("one of {}", names.join(", "))
        }
    };
    let dir = name
        .strip_prefix("stage1-")
        .filter(|s| {
            s.strip_prefix("step-")
                .is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
        })
        .map(|s| run_dir.join("stage1").join(s));
    match dir {
        Some(d) if d.join("config.json").is_file() => Ok(d),
        _ => Err(field(
            "checkpoint",
            format!(
                "{name:?} is not a Stage 1 checkpoint of the job: {}",
                listed()
            ),
        )),
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::storage::{ObjectStore, Store};

    fn request(job: &str) -> FlightRequest {
        FlightRequest {
            job: job.into(),
            instruction: Some("go to the tree".into()),
            ..FlightRequest::default()
        }
    }

    #[test]
    fn only_a_succeeded_pvn2_job_flies() {
        let dir = std::env::temp_dir().join(format!("aviary-flight-req-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let store = Store::open(&dir.join("db.sqlite3")).unwrap();
        let objects = ObjectStore::open(&dir.join("objects"), &store).unwrap();
        let hub = Hub::new(store, objects, dir.join("jobs"));
        for (id, kind) in [("queued-pvn2", "pvn2-supervised"), ("a-rollout", "rollout")] {
            let spec = crate::jobs::kinds::parse_spec(&serde_json::json!({"kind": kind})).unwrap();
            hub.store.insert_job(id, &spec).unwrap().unwrap();
        }
        let problem = |id: &str| match check(&hub, &request(id), 0) {
            Err(e) => (e.field, e.problem),
            Ok(_) => panic!("{id} flew"),
        };
        let (field, why) = problem("queued-pvn2");
        assert_eq!(field, "job");
        assert!(why.contains("queued"), "{why}");
        let (field, why) = problem("a-rollout");
        assert_eq!(field, "job");
        assert!(why.contains("trained PVN2"), "{why}");
        assert_eq!(problem("nothing").0, "job");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
