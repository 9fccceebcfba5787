//! `pvn2-eval` jobs: fly a finished PVN2 job's policy (`start_from`: a `pvn2-supervised` or
//! `pvn2-sureal` job) on an instruction file sent in the config, or on the run's held-out
//! generated episodes, and score the flights with drif's metrics: `aviary eval pvn2` over
//! HTTP. The trained job is only read; its networks are the newest it saved. A few-shot
//! PVN2 grounds every frame through the server's object database as it is when this job
//! runs.

use serde::{Deserialize, Serialize};

use aviary_learners::pipeline::Progress;
use aviary_learners::pvn::eval::EvalSet;
use aviary_learners::pvn::few_shot::Pvn2Grounding;
use aviary_learners::runs::pvn2::{
    Pvn2EvalPolicy, eval_set, evaluate_policy, load_baseline, load_networks_with, read_config,
};
use aviary_proto::FieldError;
use aviary_proto::jobs::{Job, JobSpec, KindRules, StartFrom};
use aviary_sim::instructions::InstructionSet;
use aviary_sim::render::Renderer;

use super::pvn2::{TRAINED_PVN2, eval_metrics};
use crate::jobs::episode_logging::finish_training_job;
use crate::jobs::hub::JobContext;
use crate::jobs::job_error::JobError;
use crate::jobs::job_kind::{ConfigDoc, JobKindDef, config_field, decode_config, require_finished};
use crate::jobs::progress::JobProgress;

/// Most episodes one evaluation job flies.
const MAX_EPISODES: usize = 1_000;

/// The `pvn2-eval` kind.
pub struct Pvn2Eval;

/// Which policy a `pvn2-eval` job flies.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "kebab-case")]
pub enum Pvn2EvalJobPolicy {
    /// The trained PVN2 (Stage 1 and Stage 2, or SuReAL's networks).
    #[default]
    Student,
    /// The carrot-planner oracle (the upper bound on these instructions).
    Oracle,
    /// The run's instruction-blind average baseline.
    Baseline,
    /// The trained Stage 2 flying on ground-truth visitation maps (Stage 2's upper bound).
    GroundTruthMaps,
}

/// A `pvn2-eval` job's config.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Pvn2EvalJobConfig {
    /// The instructions to fly, an instruction file as `aviary instructions` writes it
    /// (`{"instructions": [{"world", "layout", "text", "path", "start_yaw"?}]}`: layouts,
    /// texts and ground-truth paths in world ENU metres). Absent: the trained run's held-out
    /// generated evaluation episodes.
    pub instructions: Option<InstructionSet>,
    /// Episodes to fly (1-1000; default: every instruction, or the run's `eval.episodes`).
    #[schema(minimum = 1, maximum = 1000)]
    pub episodes: Option<usize>,
    /// Which policy flies.
    pub policy: Pvn2EvalJobPolicy,
    /// Stop when P(stop) exceeds this, in [0, 1] (default: the run's `policy.stop_threshold`).
    #[schema(minimum = 0.0, maximum = 1.0)]
    pub stop_threshold: Option<f64>,
}

fn config(spec: &JobSpec) -> Result<Pvn2EvalJobConfig, FieldError> {
    let config: Pvn2EvalJobConfig = decode_config(spec)?;
    if let Some(n) = config.episodes
        && !(1..=MAX_EPISODES).contains(&n)
    {
        return Err(FieldError::new(
            "config.episodes",
            format!("must be between 1 and {MAX_EPISODES}"),
        ));
    }
    if let Some(t) = config.stop_threshold
        && !(0.0..=1.0).contains(&t)
    {
        return Err(FieldError::new(
            "config.stop_threshold",
            "must be between 0 and 1",
        ));
    }
    if let Some(set) = &config.instructions {
        if set.instructions.is_empty() {
            return Err(FieldError::new(
                "config.instructions.instructions",
                "the file has no instructions",
            ));
        }
        set.validate()
            .map_err(|f| config_field(FieldError::new(format!("instructions.{}", f.field), f.problem)))?;
    }
    Ok(config)
}

impl JobKindDef for Pvn2Eval {
    fn name(&self) -> &'static str {
        "pvn2-eval"
    }

    fn summary(&self) -> &'static str {
        "evaluates a finished PVN2 job (`start_from`, a succeeded pvn2-supervised or pvn2-sureal job) on the instruction file in `config.instructions`, or on its held-out generated episodes: flies the trained policy (or the oracle, the baseline, Stage 2 on ground-truth maps) and streams drif's metrics (`eval/success_rate`, `eval/emd_m`, ...); the result is the evaluation report with every episode's outcome."
    }

    fn rules(&self) -> KindRules {
        KindRules {
            start_from: StartFrom::Required,
            ..KindRules::default()
        }
    }

    fn config_doc(&self) -> ConfigDoc {
        ConfigDoc::of::<Pvn2EvalJobConfig>(
            "A pvn2-eval job's config (examples/jobs/pvn2-eval.json); every field is optional. `instructions` holds an instruction file's content (`aviary instructions --out FILE` writes one), validated as `aviary eval pvn2 --instructions` does (422 naming the field).",
        )
    }

    fn check_config(&self, spec: &JobSpec) -> Result<(), FieldError> {
        config(spec).map(|_| ())
    }

    fn check_start(&self, _spec: &JobSpec, start: &Job) -> Result<(), FieldError> {
        require_finished(start, &TRAINED_PVN2, self.name(), "evaluates")
    }

    fn run(&self, ctx: &JobContext) -> Result<(), JobError> {
        let c = config(&ctx.job.spec)?;
        let Some(start) = &ctx.job.spec.start_from else {
            return Err(FieldError::new("start_from", "is required").into());
        };
        let run_dir = ctx.hub.job_dir(start).join("run");
        let mut cfg = read_config(&run_dir)?;
        if let Some(t) = c.stop_threshold {
            cfg.policy.stop_threshold = t;
        }
        let set = match c.instructions {
            Some(set) => EvalSet::File {
                set,
                limit: c.episodes,
            },
            None => eval_set(&cfg, c.episodes.unwrap_or(cfg.eval.episodes)),
        };
        // Inference runs on the CPU backend: batches are small and frames come from the CPU.
        let device = aviary_learners::device::Device::flex();
        let mut renderer = Renderer::new().map_err(|e| JobError::Failed(e.to_string()))?;
        let flies_networks = matches!(
            c.policy,
            Pvn2EvalJobPolicy::Student | Pvn2EvalJobPolicy::GroundTruthMaps
        );
        let nets = if flies_networks {
            let db = if cfg.grounding == Pvn2Grounding::FewShot {
                let db = ctx
                    .hub
                    .objects
                    .snapshot(&ctx.hub.store)
                    .map_err(|e| JobError::Failed(e.to_string()))?;
                ctx.log(format!("grounding through the object database ({} objects)", db.len()));
                Some(db)
            } else {
                None
            };
            Some(load_networks_with(&run_dir, db.as_ref(), &device)?.1)
        } else {
            None
        };
        let baseline = match c.policy {
            Pvn2EvalJobPolicy::Baseline => Some(load_baseline(&run_dir)?),
            _ => None,
        };
        let policy = match (c.policy, &nets, &baseline) {
            (Pvn2EvalJobPolicy::Student, Some(n), _) => Pvn2EvalPolicy::Student(n),
            (Pvn2EvalJobPolicy::GroundTruthMaps, Some(n), _) => Pvn2EvalPolicy::GroundTruthMaps(n),
            (Pvn2EvalJobPolicy::Baseline, _, Some(b)) => Pvn2EvalPolicy::Baseline(b),
            _ => Pvn2EvalPolicy::Oracle,
        };
        ctx.log(format!(
            "evaluating {} of job {start} on {} episodes",
            policy.label(),
            set.len()
        ));
        let mut progress = JobProgress::new(ctx, 0);
        progress.stage("evaluation", set.len() as u64);
        let report = evaluate_policy(&cfg, &mut renderer, &set, policy, &device, &mut |done| {
            progress.update(done as u64, "episodes flown");
        })?;
        eval_metrics(&mut progress, "eval", &report, 0);
        ctx.hub.episodes.fetch_add(
            report.all.episodes as u64,
            std::sync::atomic::Ordering::Relaxed,
        );
        finish_training_job(ctx, &[], &cfg.vision, &report)
    }
}

#[cfg(test)]
mod tests {
    fn field_of(spec: serde_json::Value) -> String {
        super::super::parse_spec(&spec).map_or_else(|e| e.field, |_| String::from("(accepted)"))
    }

    #[test]
    fn pvn2_eval_checks_its_instruction_file() {
        let eval = |config: serde_json::Value| serde_json::json!({"kind": "pvn2-eval", "start_from": "pvn2-toy", "config": config});
        assert_eq!(field_of(eval(serde_json::json!({}))), "(accepted)");
        assert_eq!(
            field_of(serde_json::json!({"kind": "pvn2-eval"})),
            "start_from"
        );
        assert_eq!(
            field_of(eval(
                serde_json::json!({"instructions": {"instructions": []}})
            )),
            "config.instructions.instructions"
        );
        let bad_path = serde_json::json!({"instructions": {"instructions": [{
            "world": "arena-cage", "layout": [], "text": "go to the tree", "path": [[1.0, 1.0]]
        }]}});
        assert_eq!(
            field_of(eval(bad_path)),
            "config.instructions.instructions[0].path"
        );
        let unknown = serde_json::json!({"instructions": {"instructions": [{
            "world": "arena-cage", "layout": [{"name": "unicorn", "position": [2.0, 2.0]}],
            "text": "go to the unicorn", "path": [[1.0, 1.0], [2.0, 1.5]]
        }]}});
        assert_eq!(
            field_of(eval(unknown)),
            "config.instructions.instructions[0].layout[0].name"
        );
        assert_eq!(
            field_of(eval(serde_json::json!({"policy": "teleport"}))),
            "config.policy"
        );
        assert_eq!(
            field_of(eval(serde_json::json!({"episodes": 0}))),
            "config.episodes"
        );
        assert_eq!(
            field_of(eval(serde_json::json!({"stop_threshold": 1.5}))),
            "config.stop_threshold"
        );
    }
}
