//! What each job kind does. Orchard and PVN2 jobs run their task's learner in the job's
//! directory (so a restarted job resumes from its checkpoints; PVN2 in `pvn2_job.rs`);
//! rollouts fly expert episodes and keep each episode's record.

use std::sync::atomic::Ordering;

use aviary_learners::LearnError;
use aviary_learners::orchard::train_orchard;
use aviary_learners::pipeline::Progress;
use aviary_proto::events::JobEvent;
use aviary_proto::jobs::{JobKind, JobSpec};
use aviary_proto::{EpisodeSpec, FieldError, PolicySpec};

use aviary_sim::episode::vision::VisionConfig;
use aviary_sim::render::Renderer;

use super::episode_logging::{finish_training_job, log_episode, write_record};
use super::hub::JobContext;
use super::job_configs::{
    field_error, grounding_config, orchard_config, pvn2_config, rollout_config,
};
use super::job_error::JobError;
use super::progress::JobProgress;
use crate::episode_log::LogExtras;
use crate::storage::now;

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
