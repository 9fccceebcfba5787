//! The job-kind interface: everything the server needs from a kind of job. A kind names
//! itself, says which of a spec's own fields it admits ([`KindRules`]: `start_from`, the Ray
//! executor, `rollout`), parses and checks its `config`, documents it for /openapi.json,
//! checks the job it starts from, and runs. Each kind is one file of `jobs/kinds/`, listed
//! once in the registry (`jobs/kinds/mod.rs`); submission, the OpenAPI document and the CLI
//! read every kind from there.

use aviary_proto::FieldError;
use aviary_proto::jobs::{Job, JobSpec, JobState, KindRules};
use serde_json::Value;
use utoipa::openapi::{RefOr, schema::Schema};

use super::hub::JobContext;
use super::job_error::JobError;

/// One kind of job. Implementations are stateless values in the registry; the job's state
/// lives in its directory (`ctx.dir`), so a restarted job resumes from what it wrote.
pub trait JobKindDef: Sync {
    /// The JSON spelling of `kind` (`orchard-dagger`, `pvn2-eval`, ...).
    fn name(&self) -> &'static str;

    /// What a job of this kind does, one or two sentences (the OpenAPI document's description
    /// of the kind's spec, `aviary kinds`).
    fn summary(&self) -> &'static str;

    /// Which of the spec's own fields the kind admits.
    fn rules(&self) -> KindRules {
        KindRules::default()
    }

    /// The kind's `config` in the OpenAPI document.
    fn config_doc(&self) -> ConfigDoc;

    /// Parses and checks the spec's `config` (and whatever else of the spec only this kind
    /// knows), naming the first bad field as a dotted path (`config.stage1.steps`).
    fn check_config(&self, spec: &JobSpec) -> Result<(), FieldError>;

    /// Checks the job the spec's `start_from` names, as stored (called at submission for
    /// kinds whose rules admit `start_from`). Errors name `start_from`.
    fn check_start(&self, spec: &JobSpec, start: &Job) -> Result<(), FieldError> {
        let _ = (spec, start);
        Ok(())
    }

    /// Runs the job of `ctx` to completion, or until it is cancelled (after checkpointing).
    fn run(&self, ctx: &JobContext) -> Result<(), JobError>;
}

/// A kind's `config` in the OpenAPI document.
#[derive(Debug, Clone)]
pub struct ConfigDoc {
    /// The `config` property's schema: a `$ref` into the components, or inline.
    pub schema: Value,
    /// The component schemas it refers to, `(name, schema)`.
    pub components: Vec<(String, Value)>,
}

/// Where the OpenAPI document keeps its component schemas.
pub const SCHEMAS: &str = "#/components/schemas";

impl ConfigDoc {
    /// A config of type `T` (its generated schema and everything it refers to), described
    /// by `description`.
    pub fn of<T: utoipa::ToSchema>(description: &str) -> Self {
        Self {
            schema: serde_json::json!({
                "$ref": format!("{SCHEMAS}/{}", T::name()),
                "description": description,
            }),
            components: schemas_of::<T>(),
        }
    }

    /// A config with an inline schema and no components.
    pub fn inline(schema: Value) -> Self {
        Self {
            schema,
            components: Vec::new(),
        }
    }
}

/// The schemas utoipa generates for `T` and everything it refers to, as JSON.
pub fn schemas_of<T: utoipa::ToSchema>() -> Vec<(String, Value)> {
    let mut v: Vec<(String, RefOr<Schema>)> = Vec::new();
    T::schemas(&mut v);
    v.push((T::name().into_owned(), T::schema()));
    v.into_iter()
        .map(|(name, s)| (name, serde_json::to_value(s).unwrap_or(Value::Null)))
        .collect()
}

/// The spec's `config` decoded as `T` (errors name the field under `config.`).
pub fn decode_config<T: serde::de::DeserializeOwned>(spec: &JobSpec) -> Result<T, FieldError> {
    let value = Value::Object(spec.config.clone());
    serde_path_to_error::deserialize(&value).map_err(|e| field_error("config", e))
}

/// A learner config's own validation error as the spec's field (`config.` in front).
pub fn config_field(e: FieldError) -> FieldError {
    FieldError::new(format!("config.{}", e.field), e.problem)
}

/// Checks that `start` (the job `start_from` names) is one of `kinds` and has succeeded;
/// `purpose` says what the new job does with it ("continues only from", "evaluates").
pub fn require_finished(
    start: &Job,
    kinds: &[&str],
    own: &str,
    purpose: &str,
) -> Result<(), FieldError> {
    let bad = |problem: String| FieldError::new("start_from", problem);
    if !kinds.contains(&start.kind.as_str()) {
        return Err(bad(format!(
            "job {:?} is a {} job; a {own} job {purpose} a {} job",
            start.id,
            start.kind,
            kinds.join(" or ")
        )));
    }
    if start.state != JobState::Succeeded {
        return Err(bad(format!(
            "job {:?} has not succeeded (it is {}); start from a finished job",
            start.id,
            start.state.as_str()
        )));
    }
    Ok(())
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
