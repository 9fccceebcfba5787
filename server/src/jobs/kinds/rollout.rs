//! `rollout` jobs: fly `rollout.episodes` expert episodes and keep each one's record and
//! MCAP log (a restarted job flies only the episodes it has not logged).

use std::sync::atomic::Ordering;

use aviary_proto::events::JobEvent;
use aviary_proto::jobs::{JobSpec, KindRules, RolloutSpec};
use aviary_proto::{EpisodeSpec, FieldError, PolicySpec, WorldSpec};
use aviary_sim::episode::vision::VisionConfig;
use aviary_sim::render::Renderer;

use crate::jobs::episode_logging::{log_episode, write_record};
use crate::jobs::hub::JobContext;
use crate::jobs::job_error::JobError;
use crate::jobs::job_kind::{ConfigDoc, JobKindDef};
use crate::storage::now;

/// The `rollout` kind.
pub struct Rollout;

/// The rollout settings of a spec, and the world they name.
fn settings(spec: &JobSpec) -> (RolloutSpec, WorldSpec) {
    let r = spec.rollout.clone().unwrap_or_default();
    let mut world = WorldSpec::preset(r.world);
    if let Some(s) = r.scenario {
        world.scenario = s;
    }
    (r, world)
}

impl JobKindDef for Rollout {
    fn name(&self) -> &'static str {
        "rollout"
    }

    fn summary(&self) -> &'static str {
        "flies `rollout.episodes` expert episodes and logs each one."
    }

    fn rules(&self) -> KindRules {
        KindRules {
            rollout: true,
            ..KindRules::default()
        }
    }

    fn config_doc(&self) -> ConfigDoc {
        ConfigDoc::inline(serde_json::json!({
            "type": "object",
            "additionalProperties": false,
            "maxProperties": 0,
            "description": "Rollouts take no config (`{}`); their settings are in `rollout`."
        }))
    }

    fn check_config(&self, spec: &JobSpec) -> Result<(), FieldError> {
        if spec.config.is_empty() {
            Ok(())
        } else {
            Err(FieldError::new(
                "config",
                "rollout jobs take no config; their settings are in \"rollout\"",
            ))
        }
    }

    fn run(&self, ctx: &JobContext) -> Result<(), JobError> {
        let (r, world) = settings(&ctx.job.spec);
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
                    renderer =
                        Some(Renderer::new().map_err(|e| JobError::Failed(e.to_string()))?);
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
            let _ = ctx.hub.store.set_progress(
                &ctx.job.id,
                "rollout",
                (i + 1) as f64 / r.episodes as f64,
            );
        }
        Ok(())
    }
}
