//! What each job kind does. Orchard jobs run the orchard learner in the job's directory
//! (so a restarted job resumes from its checkpoints); rollouts fly expert episodes and keep
//! each episode's record.

use std::sync::atomic::Ordering;

use aviary_learners::LearnError;
use aviary_learners::orchard::{OrchardTrainConfig, Progress, train_orchard};
use aviary_proto::jobs::{JobKind, JobSpec, RolloutSpec};
use aviary_proto::{EpisodeSpec, FieldError, OrchardScenario, PolicySpec, WorldKind, WorldSpec};

use aviary_sim::episode::vision::VisionConfig;
use aviary_sim::render::Renderer;

use super::scheduler::JobContext;
use crate::episode_log::{render_frames, write_mcap};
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
    let value = if spec.config.is_null() {
        serde_json::json!({})
    } else {
        spec.config.clone()
    };
    let mut cfg: OrchardTrainConfig = serde_json::from_value(value).map_err(|e| {
        // serde names the unknown or mistyped field in its message.
        FieldError::new("config", e.to_string())
    })?;
    cfg.seed = spec.seed;
    if spec.kind == JobKind::OrchardImitation {
        cfg.dagger.learner_steps = 0;
    }
    cfg.validate()
        .map_err(|e| FieldError::new(format!("config.{}", e.field), e.problem))?;
    Ok(cfg)
}

/// The rollout settings of a spec, checked.
pub fn rollout_config(spec: &JobSpec) -> Result<(RolloutSpec, WorldSpec), FieldError> {
    let r = spec.rollout.clone().unwrap_or_default();
    let kind = WorldKind::parse(&r.world).ok_or_else(|| {
        FieldError::new(
            "rollout.world",
            format!(
                "unknown world {:?}; expected orchard, arena-cage or arena-large",
                r.world
            ),
        )
    })?;
    let mut world = WorldSpec::preset(kind);
    if let Some(s) = &r.scenario {
        world.scenario = OrchardScenario::parse(s).ok_or_else(|| {
            FieldError::new(
                "rollout.scenario",
                format!("unknown scenario {s:?}; expected head-on, hidden or no-fruit"),
            )
        })?;
    }
    Ok((r, world))
}

/// Checks a spec fully (what `POST /v1/jobs` answers 422 for).
pub fn validate(spec: &JobSpec) -> Result<(), FieldError> {
    spec.validate_basic()?;
    match spec.kind {
        JobKind::OrchardImitation | JobKind::OrchardDagger => orchard_config(spec).map(|_| ()),
        JobKind::Rollout => {
            if !(spec.config.is_null() || spec.config.as_object().is_some_and(|o| o.is_empty())) {
                return Err(FieldError::new(
                    "config",
                    "not used by rollout jobs; use \"rollout\"",
                ));
            }
            rollout_config(spec).map(|_| ())
        }
    }
}

/// Runs the job of `ctx` to completion (or cancellation).
pub fn run(ctx: &JobContext) -> Result<(), JobError> {
    std::fs::create_dir_all(&ctx.dir)
        .map_err(|e| JobError::Failed(format!("{}: {e}", ctx.dir.display())))?;
    match ctx.job.kind {
        JobKind::OrchardImitation | JobKind::OrchardDagger => run_orchard(ctx),
        JobKind::Rollout => run_rollout(ctx),
    }
}

struct JobProgress<'a> {
    ctx: &'a JobContext,
    stage: String,
    total: u64,
    last_write: f64,
    batch: u64,
}

impl Progress for JobProgress<'_> {
    fn stage(&mut self, name: &str, total: u64) {
        self.stage = name.to_string();
        self.total = total.max(1);
        let _ = self.ctx.hub.store.set_progress(&self.ctx.job.id, name, 0.0);
        self.ctx
            .emit(serde_json::json!({"type": "stage", "stage": name, "total": total}));
    }
    fn update(&mut self, done: u64, message: &str) {
        let t = now();
        if t - self.last_write > 0.5 {
            self.last_write = t;
            let p = (done as f64 / self.total as f64).clamp(0.0, 1.0);
            let _ = self
                .ctx
                .hub
                .store
                .set_progress(&self.ctx.job.id, &self.stage, p);
            self.ctx.emit(serde_json::json!({"type": "progress", "stage": self.stage, "done": done, "total": self.total, "message": message}));
        }
    }
    fn log(&mut self, line: &str) {
        tracing::info!(job = %self.ctx.job.id, "{line}");
        self.ctx
            .emit(serde_json::json!({"type": "log", "line": line}));
    }
    fn metric(&mut self, name: &str, step: u64, value: f64) {
        if name == "train/cross_entropy" {
            // Reported every 100 steps.
            self.ctx
                .hub
                .train_samples
                .fetch_add(100 * self.batch, Ordering::Relaxed);
        }
        self.ctx.emit(
            serde_json::json!({"type": "metric", "name": name, "step": step, "value": value}),
        );
    }
    fn cancelled(&self) -> bool {
        self.ctx.stop_requested()
    }
}

fn run_orchard(ctx: &JobContext) -> Result<(), JobError> {
    let cfg = orchard_config(&ctx.job.spec)?;
    let (device, label) = aviary_learners::device::select(None)?;
    ctx.emit(serde_json::json!({"type": "log", "line": format!("learner device {label}")}));
    let mut progress = JobProgress {
        ctx,
        stage: String::new(),
        total: 1,
        last_write: 0.0,
        batch: cfg.student.batch as u64,
    };
    let report = train_orchard(&cfg, &ctx.dir.join("run"), &device, &mut progress)?;
    let e = &report.eval;
    for (name, v) in [
        ("eval/success_head_on", e.head_on.success_rate),
        ("eval/success_hidden", e.hidden.success_rate),
        ("eval/success_overall", e.overall.success_rate),
    ] {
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
    let dir = ctx.dir.join("episodes");
    std::fs::create_dir_all(&dir)
        .map_err(|e| JobError::Failed(format!("{}: {e}", dir.display())))?;
    let mut renderer = Renderer::new().map_err(|e| JobError::Failed(e.to_string()))?;
    for (i, rec) in records.iter().enumerate() {
        log_episode(
            &mut renderer,
            rec,
            &cfg.vision,
            &dir.join(format!("{i:06}.mcap")),
        )?;
        ctx.emit(serde_json::json!({"type": "episode", "index": i, "summary": rec.summary}));
    }
    let report_json = serde_json::to_value(&report).map_err(|e| JobError::Failed(e.to_string()))?;
    ctx.emit(serde_json::json!({"type": "result", "report": report_json}));
    Ok(())
}

/// Most frames one episode log holds (longer episodes are thinned evenly).
const MAX_LOGGED_FRAMES: usize = 600;

/// Writes `rec` as an MCAP episode log at `path`, its frames re-rendered with `vision`.
fn log_episode(
    renderer: &mut Renderer,
    rec: &aviary_proto::EpisodeRecord,
    vision: &VisionConfig,
    path: &std::path::Path,
) -> Result<(), JobError> {
    let failed = |e: crate::episode_log::EpisodeLogError| JobError::Failed(e.to_string());
    let frames = render_frames(rec, vision, renderer, 1, MAX_LOGGED_FRAMES).map_err(failed)?;
    write_mcap(rec, &frames, vision, path).map_err(failed)?;
    Ok(())
}

/// Writes an episode record as JSON, atomically.
fn write_record(path: &std::path::Path, rec: &aviary_proto::EpisodeRecord) -> Result<(), JobError> {
    let text = serde_json::to_string(rec).map_err(|e| JobError::Failed(e.to_string()))?;
    crate::storage::write_atomic(path, text.as_bytes()).map_err(|e| JobError::Failed(e.to_string()))
}

fn run_rollout(ctx: &JobContext) -> Result<(), JobError> {
    let (r, world) = rollout_config(&ctx.job.spec)?;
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
        ctx.emit(serde_json::json!({"type": "episode", "index": i, "summary": summary}));
        ctx.emit(serde_json::json!({"type": "metric", "name": "rollout/success_rate", "step": i + 1, "value": successes as f64 / (i + 1) as f64}));
        let _ =
            ctx.hub
                .store
                .set_progress(&ctx.job.id, "rollout", (i + 1) as f64 / r.episodes as f64);
    }
    Ok(())
}
