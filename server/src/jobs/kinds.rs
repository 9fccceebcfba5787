//! What each job kind does. Orchard and PVN2 jobs run their task's learner in the job's
//! directory (so a restarted job resumes from its checkpoints; PVN2 in `pvn2_job.rs`);
//! rollouts fly expert episodes and keep each episode's record.

use std::sync::atomic::Ordering;

use aviary_learners::LearnError;
use aviary_learners::grounding::job_config::GroundingJobConfig;
use aviary_learners::orchard::{OrchardTrainConfig, train_orchard};
use aviary_learners::pipeline::Progress;
use aviary_learners::pvn::config::Pvn2TrainConfig;
use aviary_proto::events::JobEvent;
use aviary_proto::jobs::{JobKind, JobSpec, RolloutSpec};
use aviary_proto::{EpisodeSpec, FieldError, PolicySpec, WorldSpec};

use aviary_sim::episode::vision::VisionConfig;
use aviary_sim::render::Renderer;

use super::progress::JobProgress;
use super::scheduler::JobContext;
use crate::episode_log::{LogExtras, render_frames, write_mcap_with_extras};
use crate::storage::now;

/// Why a job did not succeed.
#[derive(Debug, thiserror::Error)]
pub enum JobError {
    /// Stopped on request (or by shutdown) after checkpointing.
    #[error("cancelled")]
    Cancelled,
    /// The spec is invalid (caught at submission; kept for specs stored by older builds).
    #[error(transparent)]
    Invalid(#[from] FieldError),
    /// It failed.
    #[error("{0}")]
    Failed(String),
}

impl From<LearnError> for JobError {
    fn from(e: LearnError) -> Self {
        match e {
            LearnError::Cancelled => JobError::Cancelled,
            LearnError::Invalid(f) => JobError::Invalid(f),
            other => JobError::Failed(other.to_string()),
        }
    }
}

/// The orchard configuration of a spec (the job's seed replaces the config's).
pub fn orchard_config(spec: &JobSpec) -> Result<OrchardTrainConfig, FieldError> {
    let value = serde_json::Value::Object(spec.config.clone());
    let mut cfg: OrchardTrainConfig =
        serde_path_to_error::deserialize(&value).map_err(|e| field_error("config", e))?;
    cfg.seed = spec.seed;
    if spec.kind == JobKind::OrchardImitation {
        cfg.dagger.learner_steps = 0;
    }
    if spec.executor == aviary_proto::jobs::Executor::Ray {
        // Rollout actors fly whenever they are free: DAgger on Ray is asynchronous, so the
        // default (synchronous) gives way and only an explicit request is refused.
        let asked = spec
            .config
            .get("dagger")
            .and_then(|d| d.get("synchronous"))
            .is_some_and(|v| v == true);
        if asked {
            return Err(FieldError::new(
                "config.dagger.synchronous",
                "the Ray executor's rollout actors fly asynchronously; run synchronous DAgger with the local executor",
            ));
        }
        cfg.dagger.synchronous = false;
    }
    cfg.validate()
        .map_err(|e| FieldError::new(format!("config.{}", e.field), e.problem))?;
    Ok(cfg)
}

/// The PVN2 configuration of a spec (the job's seed replaces the config's).
pub fn pvn2_config(spec: &JobSpec) -> Result<Pvn2TrainConfig, FieldError> {
    let value = serde_json::Value::Object(spec.config.clone());
    let mut cfg: Pvn2TrainConfig =
        serde_path_to_error::deserialize(&value).map_err(|e| field_error("config", e))?;
    cfg.seed = spec.seed;
    if spec.kind == JobKind::Pvn2Sureal {
        // The kind says the method; a config that says otherwise is a contradiction.
        if spec.config.get("method").is_some_and(|m| m != "sureal") {
            return Err(FieldError::new(
                "config.method",
                "a pvn2-sureal job trains by SuReAL: leave method out or say \"sureal\"",
            ));
        }
        cfg.method = aviary_learners::pvn::config::Pvn2Method::Sureal;
        if cfg.grounding == aviary_learners::pvn::few_shot::Pvn2Grounding::FewShot {
            return Err(FieldError::new(
                "config.grounding",
                "a pvn2-sureal job cannot train the few-shot PVN2 yet (SuReAL's rollouts fly plain PVN2); use a pvn2-supervised job",
            ));
        }
    }
    if cfg.data.instructions.is_some() {
        return Err(FieldError::new(
            "config.data.instructions",
            "jobs fly generated instructions (a server reads no client paths); use `aviary train pvn2` for an instruction file",
        ));
    }
    if cfg.few_shot.models.is_some() {
        return Err(FieldError::new(
            "config.few_shot.models",
            "jobs train their grounding networks (a server reads no client paths); leave it out, or use `aviary train pvn2` with a model directory",
        ));
    }
    cfg.validate()
        .map_err(|e| FieldError::new(format!("config.{}", e.field), e.problem))?;
    Ok(cfg)
}

/// The grounding configuration of a spec (the job's seed replaces the training's).
pub fn grounding_config(spec: &JobSpec) -> Result<GroundingJobConfig, FieldError> {
    let value = serde_json::Value::Object(spec.config.clone());
    let mut cfg: GroundingJobConfig =
        serde_path_to_error::deserialize(&value).map_err(|e| field_error("config", e))?;
    cfg.train.seed = spec.seed;
    cfg.validate()
        .map_err(|e| FieldError::new(format!("config.{}", e.field), e.problem))?;
    Ok(cfg)
}

/// Checks that `spec`'s `start_from` names a job it can continue from: `start` is that job
/// as stored (`None`: no such job), a PVN2 job that succeeded, trained with a compatible
/// config. Errors name `start_from`.
pub fn check_start(
    spec: &JobSpec,
    start: Option<&aviary_proto::jobs::Job>,
) -> Result<(), FieldError> {
    let Some(id) = &spec.start_from else {
        return Ok(());
    };
    let bad = |problem: String| FieldError::new("start_from", problem);
    let start = start.ok_or_else(|| bad(format!("there is no job {id:?}")))?;
    if spec.kind == JobKind::Grounding {
        if start.kind != JobKind::Grounding {
            return Err(bad(format!(
                "job {id:?} is a {} job; a grounding job evaluates the networks of a grounding job",
                start.kind.as_str()
            )));
        }
        if start.state != aviary_proto::jobs::JobState::Succeeded {
            return Err(bad(format!(
                "job {id:?} has not succeeded (it is {}); start from a finished job",
                start.state.as_str()
            )));
        }
        return Ok(());
    }
    if !matches!(start.kind, JobKind::Pvn2Supervised | JobKind::Pvn2Sureal) {
        return Err(bad(format!(
            "job {id:?} is a {} job; a PVN2 job continues only from a PVN2 job",
            start.kind.as_str()
        )));
    }
    if start.state != aviary_proto::jobs::JobState::Succeeded {
        return Err(bad(format!(
            "job {id:?} has not succeeded (it is {}); continue from a finished job",
            start.state.as_str()
        )));
    }
    let (old, new) = (pvn2_config(&start.spec)?, pvn2_config(spec)?);
    aviary_learners::pvn::start_from::check_compatible(&old, &new).map_err(|e| match e {
        LearnError::Invalid(f) => f,
        other => bad(other.to_string()),
    })
}

/// The rollout settings of a spec.
pub fn rollout_config(spec: &JobSpec) -> (RolloutSpec, WorldSpec) {
    let r = spec.rollout.clone().unwrap_or_default();
    let mut world = WorldSpec::preset(r.world);
    if let Some(s) = r.scenario {
        world.scenario = s;
    }
    (r, world)
}

/// A serde error at a path as the field it names: the path (under `prefix`), and for unknown
/// or missing fields the field itself.
pub fn field_error(prefix: &str, e: serde_path_to_error::Error<serde_json::Error>) -> FieldError {
    let path = e.path().to_string();
    let inner = e.into_inner();
    let msg = inner.to_string();
    // An unknown field's path ends at the field; a missing one's at the object lacking it.
    let named = msg
        .split("missing field `")
        .nth(1)
        .and_then(|rest| rest.split('`').next())
        .map(str::to_string);
    let mut parts: Vec<&str> = Vec::new();
    if !prefix.is_empty() {
        parts.push(prefix);
    }
    if path != "." && !path.is_empty() {
        parts.push(&path);
    }
    if let Some(n) = &named {
        parts.push(n);
    }
    // serde_json appends " at line L column C", which means nothing for a parsed value.
    let problem = msg
        .rsplit_once(" at line ")
        .map_or(msg.as_str(), |(m, _)| m)
        .to_string();
    FieldError::new(parts.join("."), problem)
}

/// Parses and checks a submitted spec (what `POST /v1/jobs` answers 422 for): the spec's own
/// fields, then its kind's config, naming the first bad field.
pub fn parse_spec(value: &serde_json::Value) -> Result<JobSpec, FieldError> {
    let spec: JobSpec = serde_path_to_error::deserialize(value).map_err(|e| field_error("", e))?;
    spec.validate_basic()?;
    match spec.kind {
        JobKind::OrchardImitation | JobKind::OrchardDagger => {
            orchard_config(&spec)?;
        }
        JobKind::Pvn2Supervised | JobKind::Pvn2Sureal => {
            pvn2_config(&spec)?;
        }
        JobKind::Grounding => {
            grounding_config(&spec)?;
        }
        JobKind::Rollout => {
            if !spec.config.is_empty() {
                return Err(FieldError::new(
                    "config",
                    "rollout jobs take no config; their settings are in \"rollout\"",
                ));
            }
        }
    }
    Ok(spec)
}

/// Checks a stored spec fully.
pub fn validate(spec: &JobSpec) -> Result<(), FieldError> {
    let value = serde_json::to_value(spec).map_err(|e| FieldError::new("", e.to_string()))?;
    parse_spec(&value).map(|_| ())
}

/// Runs the job of `ctx` to completion (or cancellation).
pub fn run(ctx: &JobContext) -> Result<(), JobError> {
    std::fs::create_dir_all(&ctx.dir)
        .map_err(|e| JobError::Failed(format!("{}: {e}", ctx.dir.display())))?;
    if ctx.job.spec.executor == aviary_proto::jobs::Executor::Ray {
        let Some(cluster) = ctx.hub.ray.get() else {
            return Err(JobError::Failed(
                "this job runs on Ray, but the server was started without --ray-address".into(),
            ));
        };
        return super::ray_executor::run(ctx, cluster);
    }
    match ctx.job.kind {
        JobKind::OrchardImitation | JobKind::OrchardDagger => run_orchard(ctx),
        JobKind::Rollout => run_rollout(ctx),
        JobKind::Pvn2Supervised | JobKind::Pvn2Sureal => super::pvn2_job::run(ctx),
        JobKind::Grounding => super::grounding_job::run(ctx),
    }
}

fn run_orchard(ctx: &JobContext) -> Result<(), JobError> {
    let cfg = orchard_config(&ctx.job.spec)?;
    let (device, label) = aviary_learners::device::select(None)?;
    ctx.log(format!("learner device {label}"));
    let mut progress = JobProgress::new(ctx, cfg.student.batch as u64);
    let report = train_orchard(&cfg, &ctx.dir.join("run"), &device, &mut progress)?;
    let e = &report.eval;
    for (name, v) in report.final_metrics() {
        progress.metric(name, report.steps, v);
    }
    ctx.hub.episodes.fetch_add(
        (e.overall.episodes + e.no_fruit.episodes) as u64,
        Ordering::Relaxed,
    );
    // Log a few of the final student's episodes (head-on and hidden pairs).
    let (_, nets, _) =
        aviary_learners::orchard::pipeline::load_networks(&ctx.dir.join("run"), &device)?;
    let records =
        aviary_learners::orchard::pipeline::record_student_episodes(&cfg, &nets, 1, &device)?;
    let logged: Vec<_> = records
        .into_iter()
        .map(|r| (r, LogExtras::default()))
        .collect();
    finish_training_job(ctx, &logged, &cfg.vision, &report)
}

/// The end of a training job: logs its final episodes (`(record, extra channels)`, numbered in
/// order) as MCAP with an `episode` event each, then emits the report as the `result` event.
pub(super) fn finish_training_job<R: serde::Serialize>(
    ctx: &JobContext,
    episodes: &[(aviary_proto::EpisodeRecord, LogExtras)],
    vision: &VisionConfig,
    report: &R,
) -> Result<(), JobError> {
    let dir = ctx.dir.join("episodes");
    std::fs::create_dir_all(&dir)
        .map_err(|e| JobError::Failed(format!("{}: {e}", dir.display())))?;
    let mut renderer = Renderer::new().map_err(|e| JobError::Failed(e.to_string()))?;
    for (i, (rec, extras)) in episodes.iter().enumerate() {
        log_episode_with_extras(
            &mut renderer,
            rec,
            vision,
            extras,
            &dir.join(format!("{i:06}.mcap")),
        )?;
        ctx.emit(&JobEvent::Episode {
            index: i as u64,
            summary: Box::new(rec.summary.clone()),
            time: now(),
        });
    }
    let report_json = serde_json::to_value(report).map_err(|e| JobError::Failed(e.to_string()))?;
    ctx.emit(&JobEvent::Result {
        report: report_json,
        time: now(),
    });
    Ok(())
}

/// Most frames one episode log holds (longer episodes are thinned evenly).
const MAX_LOGGED_FRAMES: usize = 600;

/// Writes `rec` as an MCAP episode log at `path`, its frames re-rendered with `vision`.
pub(crate) fn log_episode(
    renderer: &mut Renderer,
    rec: &aviary_proto::EpisodeRecord,
    vision: &VisionConfig,
    path: &std::path::Path,
) -> Result<(), JobError> {
    log_episode_with_extras(renderer, rec, vision, &LogExtras::default(), path)
}

/// [`log_episode`] with extra channels (PVN2's predicted distributions, SuReAL's rewards).
fn log_episode_with_extras(
    renderer: &mut Renderer,
    rec: &aviary_proto::EpisodeRecord,
    vision: &VisionConfig,
    extras: &LogExtras,
    path: &std::path::Path,
) -> Result<(), JobError> {
    let failed = |e: crate::episode_log::EpisodeLogError| JobError::Failed(e.to_string());
    let frames = render_frames(rec, vision, renderer, 1, MAX_LOGGED_FRAMES).map_err(failed)?;
    write_mcap_with_extras(rec, &frames, vision, extras, path).map_err(failed)?;
    Ok(())
}

/// Writes an episode record as JSON, atomically.
fn write_record(path: &std::path::Path, rec: &aviary_proto::EpisodeRecord) -> Result<(), JobError> {
    let text = serde_json::to_string(rec).map_err(|e| JobError::Failed(e.to_string()))?;
    crate::storage::write_atomic(path, text.as_bytes()).map_err(|e| JobError::Failed(e.to_string()))
}

fn run_rollout(ctx: &JobContext) -> Result<(), JobError> {
    let (r, world) = rollout_config(&ctx.job.spec);
    let dir = ctx.dir.join("episodes");
    let records = ctx.dir.join("records");
    for d in [&dir, &records] {
        std::fs::create_dir_all(d)
            .map_err(|e| JobError::Failed(format!("{}: {e}", d.display())))?;
    }
    let vision = VisionConfig::default();
    let mut renderer = None;
    let mut successes = 0usize;
    for i in 0..r.episodes {
        if ctx.stop_requested() {
            return Err(JobError::Cancelled);
        }
        let path = records.join(format!("{i:06}.json"));
        let log = dir.join(format!("{i:06}.mcap"));
        // Episodes already logged before a restart are not flown again.
        let summary = if let Ok(text) = std::fs::read_to_string(&path)
            && let Ok(rec) = serde_json::from_str::<aviary_proto::EpisodeRecord>(&text)
            && log.exists()
        {
            rec.summary
        } else {
            let spec = EpisodeSpec::new(
                world.clone(),
                ctx.job.spec.seed.wrapping_add(i as u64),
                PolicySpec::Expert,
            );
            let rec = aviary_sim::episode::runner::run_episode(&spec)
                .map_err(|e| JobError::Failed(e.to_string()))?;
            if renderer.is_none() {
                renderer = Some(Renderer::new().map_err(|e| JobError::Failed(e.to_string()))?);
            }
            if let Some(r) = renderer.as_mut() {
                log_episode(r, &rec, &vision, &log)?;
            }
            write_record(&path, &rec)?;
            ctx.hub.episodes.fetch_add(1, Ordering::Relaxed);
            rec.summary
        };
        successes += usize::from(summary.success);
        ctx.emit(&JobEvent::Episode {
            index: i as u64,
            summary: Box::new(summary),
            time: now(),
        });
        ctx.emit(&JobEvent::Metric {
            name: "rollout/success_rate".into(),
            step: (i + 1) as u64,
            value: successes as f64 / (i + 1) as f64,
            time: now(),
        });
        let _ =
            ctx.hub
                .store
                .set_progress(&ctx.job.id, "rollout", (i + 1) as f64 / r.episodes as f64);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn field_of(spec: serde_json::Value) -> String {
        parse_spec(&spec).map_or_else(|e| e.field, |_| String::from("(accepted)"))
    }

    #[test]
    fn every_example_job_spec_is_accepted() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/jobs");
        let mut n = 0;
        for entry in std::fs::read_dir(&dir).unwrap_or_else(|e| panic!("{dir:?}: {e}")) {
            let path = entry.map(|e| e.path()).unwrap_or_default();
            if path.extension().is_none_or(|x| x != "json") {
                continue;
            }
            let text = std::fs::read_to_string(&path).unwrap_or_default();
            let value: serde_json::Value = serde_json::from_str(&text).unwrap_or_default();
            assert!(
                parse_spec(&value).is_ok(),
                "{path:?}: {:?}",
                parse_spec(&value)
            );
            n += 1;
        }
        assert!(n >= 10, "{n} example specs");
    }

    #[test]
    fn few_shot_jobs_refuse_a_model_path() {
        let spec = serde_json::json!({
            "kind": "pvn2-supervised",
            "config": {"grounding": "few-shot", "few_shot": {"models": "/etc"}}
        });
        assert_eq!(field_of(spec), "config.few_shot.models");
        let spec = serde_json::json!({
            "kind": "pvn2-sureal",
            "config": {"grounding": "few-shot"}
        });
        assert_eq!(field_of(spec), "config.grounding");
        let spec = serde_json::json!({
            "kind": "pvn2-supervised",
            "config": {"grounding": "few-shot", "method": "sureal"}
        });
        assert_eq!(field_of(spec), "config.method");
    }

    #[test]
    fn ray_jobs_run_dagger_asynchronously() {
        let ray = |config: serde_json::Value| serde_json::json!({"kind": "orchard-dagger", "executor": "ray", "config": config});
        let spec = ray(serde_json::json!({"dagger": {"synchronous": true}}));
        assert_eq!(field_of(spec), "config.dagger.synchronous");
        let spec = parse_spec(&ray(serde_json::json!({}))).map_err(|e| e.field);
        let cfg = spec.and_then(|s| orchard_config(&s).map_err(|e| e.field));
        assert_eq!(cfg.map(|c| c.dagger.synchronous), Ok(false));
        // Local jobs keep the default, synchronous DAgger.
        let local = serde_json::json!({"kind": "orchard-dagger"});
        let cfg = parse_spec(&local).and_then(|s| orchard_config(&s));
        assert_eq!(
            cfg.map(|c| c.dagger.synchronous).map_err(|e| e.field),
            Ok(true)
        );
    }

    #[test]
    fn bad_specs_name_the_field_as_a_dotted_path() {
        use serde_json::json;
        assert_eq!(field_of(json!({"kind": "rollout", "colour": 3})), "colour");
        assert_eq!(field_of(json!({"kind": "juggling"})), "kind");
        assert_eq!(field_of(json!({"seed": 1})), "kind");
        assert_eq!(
            field_of(json!({"kind": "rollout", "rollout": {"world": "moon"}})),
            "rollout.world"
        );
        assert_eq!(
            field_of(json!({"kind": "orchard-dagger", "config": {"student": {"btch": 3}}})),
            "config.student.btch"
        );
        assert_eq!(
            field_of(json!({"kind": "orchard-dagger", "config": {"student": {"batch": "x"}}})),
            "config.student.batch"
        );
        assert_eq!(
            field_of(json!({"kind": "orchard-dagger", "config": {"student": {"batch": 0}}})),
            "config.student.batch"
        );
        assert_eq!(
            field_of(json!({"kind": "rollout", "config": {"x": 1}})),
            "config"
        );
        assert_eq!(
            field_of(json!({"kind": "rollout", "config": null})),
            "config"
        );
        assert_eq!(field_of(json!({"kind": "orchard-imitation"})), "(accepted)");
    }
}
