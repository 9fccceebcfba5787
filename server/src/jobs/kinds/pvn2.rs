//! `pvn2-supervised` and `pvn2-sureal` jobs: the PVN2 learner (`aviary train pvn2`) in the job's directory, so a
//! restarted job resumes from its checkpoints. Streams its stages, Stage 1's losses and EMD,
//! Stage 2's loss and the evaluation as metrics; logs a few evaluation episodes with the
//! predicted visitation distributions as map layers (`/pvn/visitation`, `/pvn/goal`). Jobs
//! trained by SuReAL (`pvn2-sureal`) also log rollouts with Stage 2 sampling as in training,
//! with each decision's reward by component (`/rl/reward`) and value estimate (`/rl/value`);
//! few-shot jobs (`"grounding": "few-shot"`) add the grounding map (`/grounding/map`).

use std::sync::atomic::Ordering;

use aviary_learners::pipeline::Progress;
use aviary_learners::pvn::config::Pvn2Method;
use aviary_learners::pvn::eval::EvalReport;
use aviary_learners::runs::pvn2::{load_networks, record_student_episodes, train_pvn2_from};
use aviary_learners::sureal::rollout::{RlEpisode, record_rl_episodes};

use aviary_learners::LearnError;
use aviary_learners::pvn::config::Pvn2TrainConfig;
use aviary_learners::pvn::few_shot::Pvn2Grounding;
use aviary_proto::FieldError;
use aviary_proto::jobs::{Job, JobSpec, KindRules, StartFrom};

use crate::episode_log::map_layers::visitation_layers;
use crate::episode_log::{JsonSeries, LogExtras};
use crate::jobs::episode_logging::finish_training_job;
use crate::jobs::hub::JobContext;
use crate::jobs::job_error::JobError;
use crate::jobs::job_kind::{ConfigDoc, JobKindDef, config_field, decode_config, require_finished};
use crate::jobs::progress::JobProgress;

/// A PVN2 training kind: by supervision, or by SuReAL after the supervised stages.
pub struct Pvn2Job {
    sureal: bool,
}

/// `pvn2-supervised`.
pub const SUPERVISED: Pvn2Job = Pvn2Job { sureal: false };

/// `pvn2-sureal`.
pub const SUREAL: Pvn2Job = Pvn2Job { sureal: true };

/// The kinds whose run directory holds a trained PVN2 (what `start_from` may name).
pub const TRAINED_PVN2: [&str; 2] = ["pvn2-supervised", "pvn2-sureal"];

/// The PVN2 configuration of a PVN2 job's spec (either kind; the job's seed replaces the
/// config's), with a server's rules: no client paths, the kind's method.
pub fn config(spec: &JobSpec) -> Result<Pvn2TrainConfig, FieldError> {
    let mut cfg: Pvn2TrainConfig = decode_config(spec)?;
    cfg.seed = spec.seed;
    if spec.kind == *SUREAL.name() {
        // The kind says the method; a config that says otherwise is a contradiction.
        if spec.config.get("method").is_some_and(|m| m != "sureal") {
            return Err(FieldError::new(
                "config.method",
                "a pvn2-sureal job trains by SuReAL: leave method out or say \"sureal\"",
            ));
        }
        cfg.method = Pvn2Method::Sureal;
        if cfg.grounding == Pvn2Grounding::FewShot {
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
    cfg.validate().map_err(config_field)?;
    Ok(cfg)
}

impl JobKindDef for Pvn2Job {
    fn name(&self) -> &'static str {
        TRAINED_PVN2[usize::from(self.sureal)]
    }

    fn summary(&self) -> &'static str {
        if self.sureal {
            "PVN2 trained by SuReAL: the supervised stages, then Stage 1 by supervision on the oracle data plus the states the RL side visits and Stage 2 by PPO on intrinsic rewards, concurrently; closed-loop evaluation as for pvn2-supervised. Streams RL metrics (`rl/mean_return`, `rl/success`, `rl/policy_loss`, `rl/value_loss`, `rl/entropy`, `rl/approx_kl`, `rl/reward/<component>`)."
        } else {
            "PVN2 instruction following trained by supervision (oracle flights, Stage 1 visitation prediction, Stage 2 by behaviour cloning, closed-loop evaluation against the oracle and the instruction-blind baseline)."
        }
    }

    fn rules(&self) -> KindRules {
        KindRules {
            start_from: StartFrom::Optional,
            ..KindRules::default()
        }
    }

    fn config_doc(&self) -> ConfigDoc {
        if !self.sureal {
            return ConfigDoc::of::<Pvn2TrainConfig>(
                "An `aviary train pvn2` config (examples/jobs/pvn2-supervised.json); every field is optional and defaults as shown. The job's `seed` replaces the config's; `data.instructions` is refused (jobs fly generated instructions). `\"grounding\": \"few-shot\"` trains the few-shot PVN2: the job first trains its grounding networks (`few_shot.train`, whose image size must be the `vision` size; `few_shot.models` is refused) and grounds every frame through the built-in object database; it trains without SuReAL for now (`\"method\": \"sureal\"` with it is 422 naming `config.method`). Sizes must agree across fields: `stage1.lingunet.input_channels` = `stage1.feature_channels` + 3 (+ 6 with `stage1.grounding_map`), `stage1.lingunet.size` = `stage1.ego_cells` (a multiple of 2^levels), `stage1.lingunet.text` = `stage1.embedding`; frame width and height (`vision.intrinsics`) multiples of 4 (422 naming the field otherwise).",
            );
        }
        let mut doc = ConfigDoc::of::<Pvn2TrainConfig>("");
        doc.schema = serde_json::json!({
            "allOf": [
                {"$ref": doc.schema["$ref"]},
                {"type": "object", "properties": {"method": {"type": "string", "enum": ["sureal"]}}}
            ],
            "description": "An `aviary train pvn2` config (examples/jobs/pvn2-sureal.json) whose `method` is SuReAL (leave it out or say \"sureal\"; anything else is 422); `sureal` holds its settings. Otherwise as for `pvn2-supervised`: every field optional, the job's `seed` replaces the config's, `data.instructions` is refused, and sizes must agree across fields. `\"grounding\": \"few-shot\"` is refused (422 naming `config.grounding`): few-shot PVN2 trains in `pvn2-supervised` jobs."
        });
        doc
    }

    fn check_config(&self, spec: &JobSpec) -> Result<(), FieldError> {
        config(spec).map(|_| ())
    }

    /// A PVN2 job continues from a succeeded PVN2 job trained with a compatible config (the
    /// same seed, world, vision, data and Stage 1 networks).
    fn check_start(&self, spec: &JobSpec, start: &Job) -> Result<(), FieldError> {
        require_finished(start, &TRAINED_PVN2, self.name(), "continues only from")?;
        let (old, new) = (config(&start.spec)?, config(spec)?);
        aviary_learners::pvn::start_from::check_compatible(&old, &new).map_err(|e| match e {
            LearnError::Invalid(f) => f,
            other => FieldError::new("start_from", other.to_string()),
        })
    }

    fn run(&self, ctx: &JobContext) -> Result<(), JobError> {
        run(ctx)
    }
}

/// Evaluation episodes logged with their maps at the end of a job.
const LOGGED_EPISODES: usize = 4;

/// SuReAL rollouts (sampled actions) logged with their rewards at the end of a SuReAL job.
const LOGGED_ROLLOUTS: usize = 2;

/// The reward and value channels of one rollout: a message per decision.
fn rl_series(rollout: &RlEpisode) -> Vec<JsonSeries> {
    let reward = rollout
        .steps
        .iter()
        .map(|s| (s.t, serde_json::to_value(s.reward).unwrap_or_default()))
        .collect();
    let value = rollout
        .steps
        .iter()
        .map(|s| {
            let v = serde_json::json!({
                "value": s.value,
                "log_prob": s.log_prob,
                "action": {"v": s.action[0], "w": s.action[1], "stop": s.action[2]},
            });
            (s.t, v)
        })
        .collect();
    vec![
        JsonSeries {
            topic: "/rl/reward",
            frames: reward,
        },
        JsonSeries {
            topic: "/rl/value",
            frames: value,
        },
    ]
}

/// Streams an evaluation's numbers as metrics `PREFIX/success_rate`, `PREFIX/emd_m`, ...
pub(crate) fn eval_metrics(
    progress: &mut JobProgress<'_>,
    prefix: &str,
    r: &EvalReport,
    step: u64,
) {
    let mut m = vec![
        ("success_rate", r.all.success_rate),
        ("emd_m", r.all.emd_m),
        ("nemd", r.all.nemd),
        ("semd", r.all.semd),
        ("stop_distance_median_m", r.all.stop_distance_median_m),
        ("success_goal_visible", r.goal_visible.success_rate),
        ("success_goal_not_visible", r.goal_not_visible.success_rate),
    ];
    let segs: Vec<(String, f64)> = r
        .by_segments
        .iter()
        .map(|(k, g)| (format!("success_{k}_segment"), g.success_rate))
        .collect();
    m.extend(segs.iter().map(|(k, v)| (k.as_str(), *v)));
    for (name, v) in m {
        progress.metric(&format!("{prefix}/{name}"), step, v);
    }
}

/// Runs the PVN2 job of `ctx`.
fn run(ctx: &JobContext) -> Result<(), JobError> {
    let cfg = config(&ctx.job.spec)?;
    let (device, label) = aviary_learners::device::select(None)?;
    ctx.log(format!("learner device {label}"));
    let mut progress = JobProgress::new(ctx, 0);
    let run_dir = ctx.dir.join("run");
    // A job that continues from another one takes over that job's run directory's flights
    // and Stage 1 (hard links and copies: deleting the other job later loses nothing here).
    let start = ctx
        .job
        .spec
        .start_from
        .as_ref()
        .map(|id| ctx.hub.job_dir(id).join("run"));
    let report = train_pvn2_from(&cfg, &run_dir, start.as_deref(), &device, &mut progress)?;
    let step = report.stage1.steps;
    eval_metrics(&mut progress, "eval", &report.eval, step);
    for r in [report.oracle.as_ref(), report.baseline.as_ref()]
        .into_iter()
        .flatten()
    {
        eval_metrics(&mut progress, &r.policy, r, step);
    }
    ctx.hub
        .episodes
        .fetch_add(report.eval.all.episodes as u64, Ordering::Relaxed);
    let plain = aviary_learners::device::Device::flex();
    let (_, nets) = load_networks(&run_dir, &plain)?;
    let flown = record_student_episodes(&cfg, &nets, LOGGED_EPISODES, &plain)?;
    let mut logged: Vec<_> = flown
        .into_iter()
        .map(|(rec, trace)| {
            let extras = LogExtras {
                layers: visitation_layers(&trace),
                ..LogExtras::default()
            };
            (rec, extras)
        })
        .collect();
    if cfg.method == Pvn2Method::Sureal {
        for (rec, rollout) in record_rl_episodes(&cfg, &nets, LOGGED_ROLLOUTS, &plain)? {
            let extras = LogExtras {
                series: rl_series(&rollout),
                ..LogExtras::default()
            };
            logged.push((rec, extras));
        }
    }
    finish_training_job(ctx, &logged, &cfg.vision, &report)
}
