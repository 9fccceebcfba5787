//! `orchard-imitation` and `orchard-dagger` jobs: the orchard learner (`aviary train
//! orchard`) in the job's directory, so a restarted job resumes from its checkpoints; the
//! two kinds differ only in DAgger. With `"executor": "ray"` the learner runs on the Ray
//! cluster instead (`jobs/ray_executor.rs`), DAgger's rollout actors flying asynchronously.

use std::sync::atomic::Ordering;

use aviary_learners::orchard::{OrchardTrainConfig, train_orchard};
use aviary_learners::pipeline::Progress;
use aviary_proto::FieldError;
use aviary_proto::jobs::{Executor, JobSpec, KindRules};

use crate::episode_log::LogExtras;
use crate::jobs::episode_logging::finish_training_job;
use crate::jobs::hub::JobContext;
use crate::jobs::job_error::JobError;
use crate::jobs::job_kind::{ConfigDoc, JobKindDef, config_field, decode_config};
use crate::jobs::progress::JobProgress;

/// An orchard kind: the learner with DAgger after imitation, or without.
pub struct OrchardJob {
    dagger: bool,
}

/// `orchard-imitation`: teacher data, segmenter, imitation, evaluation.
pub const IMITATION: OrchardJob = OrchardJob { dagger: false };

/// `orchard-dagger`: imitation, then DAgger rounds.
pub const DAGGER: OrchardJob = OrchardJob { dagger: true };

/// The kinds whose run directory holds a trained orchard student (what live flights fly).
pub const TRAINED_ORCHARD: [&str; 2] = ["orchard-imitation", "orchard-dagger"];

/// The orchard configuration of an orchard job's spec: the config with the job's seed, DAgger
/// off for `orchard-imitation`, and asynchronous DAgger on Ray.
pub fn config(spec: &JobSpec) -> Result<OrchardTrainConfig, FieldError> {
    let mut cfg: OrchardTrainConfig = decode_config(spec)?;
    cfg.seed = spec.seed;
    if spec.kind == *IMITATION.name() {
        cfg.dagger.learner_steps = 0;
    }
    if spec.executor == Executor::Ray {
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
    cfg.validate().map_err(config_field)?;
    Ok(cfg)
}

impl JobKindDef for OrchardJob {
    fn name(&self) -> &'static str {
        TRAINED_ORCHARD[usize::from(self.dagger)]
    }

    fn summary(&self) -> &'static str {
        if self.dagger {
            "the orchard learner with asynchronous DAgger after imitation."
        } else {
            "the orchard learner without DAgger (teacher data, segmenter, imitation, evaluation)."
        }
    }

    fn rules(&self) -> KindRules {
        KindRules {
            ray: true,
            ..KindRules::default()
        }
    }

    fn config_doc(&self) -> ConfigDoc {
        ConfigDoc::of::<OrchardTrainConfig>(
            "An `aviary train orchard` config (examples/orchard.json); every field is optional and defaults as shown. The job's `seed` replaces the config's; `orchard-imitation` switches DAgger off. Sizes must agree across fields: the segmenter's input is the rendered frame (`vision.intrinsics`), the student's the frame pooled by `downsample` (422 naming the field otherwise).",
        )
    }

    fn check_config(&self, spec: &JobSpec) -> Result<(), FieldError> {
        config(spec).map(|_| ())
    }

    fn run(&self, ctx: &JobContext) -> Result<(), JobError> {
        let cfg = config(&ctx.job.spec)?;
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
}
