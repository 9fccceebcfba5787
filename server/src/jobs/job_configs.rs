//! Each job kind's configuration read from a submitted spec: the spec's `config` object
//! decoded as the kind's learner config (errors name the field as a dotted path), the job's
//! seed in place of the config's, and the rules a server adds (no client paths, the Ray
//! executor's asynchronous DAgger).

use aviary_learners::grounding::job_config::GroundingJobConfig;
use aviary_learners::orchard::OrchardTrainConfig;
use aviary_learners::pvn::config::Pvn2TrainConfig;
use aviary_proto::jobs::{JobKind, JobSpec, RolloutSpec};
use aviary_proto::{FieldError, WorldSpec};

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
