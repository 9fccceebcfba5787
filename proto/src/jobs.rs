//! Types of the jobs API (`/v1/jobs`): what a client submits, what the server answers, and
//! the events a job streams. Times are Unix seconds (seconds since 1970-01-01 UTC, as f64).

use serde::{Deserialize, Serialize};

use crate::FieldError;

/// A job kind's name, the JSON spelling of a spec's `kind` (`rollout`, `orchard-dagger`,
/// `pvn2-eval`, ...). The set is open: the server's registry of kinds says which exist, what
/// config each takes ([`KindRules`] for the spec's own fields) and how each runs, so adding
/// a kind changes nothing here.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(transparent)]
pub struct JobKind(String);

impl JobKind {
    /// The kind named `name` (whether the server runs it is the registry's question).
    pub fn new(name: impl Into<String>) -> Self {
        Self(name.into())
    }

    /// The JSON spelling.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl PartialEq<str> for JobKind {
    fn eq(&self, other: &str) -> bool {
        self.0 == other
    }
}

impl std::fmt::Display for JobKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// Whether a kind takes a spec's `start_from`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum StartFrom {
    /// The kind starts from nothing: `start_from` is refused.
    #[default]
    Refused,
    /// The kind may continue from another job (PVN2 from its Stage 1, grounding from its
    /// networks).
    Optional,
    /// The kind works on another job (an evaluation of it): `start_from` is required.
    Required,
}

/// What a job kind admits of a spec's kind-independent fields, given by the server's
/// registry of kinds to [`JobSpec::validate_basic`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct KindRules {
    /// Whether the kind takes `start_from`.
    pub start_from: StartFrom,
    /// Whether `"executor": "ray"` runs the kind.
    pub ray: bool,
    /// Whether the kind takes `rollout` settings.
    pub rollout: bool,
}

/// Job states. `queued -> running -> succeeded | failed | cancelled`; a queued job can be
/// cancelled directly.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "kebab-case")]
pub enum JobState {
    /// Waiting for a slot.
    Queued,
    /// Running.
    Running,
    /// Finished successfully.
    Succeeded,
    /// Finished with an error (see `error`).
    Failed,
    /// Stopped on request.
    Cancelled,
}

impl JobState {
    /// The JSON spelling.
    pub fn as_str(self) -> &'static str {
        match self {
            JobState::Queued => "queued",
            JobState::Running => "running",
            JobState::Succeeded => "succeeded",
            JobState::Failed => "failed",
            JobState::Cancelled => "cancelled",
        }
    }

    /// Parses the JSON spelling.
    pub fn parse(s: &str) -> Option<Self> {
        [
            Self::Queued,
            Self::Running,
            Self::Succeeded,
            Self::Failed,
            Self::Cancelled,
        ]
        .into_iter()
        .find(|k| k.as_str() == s)
    }

    /// Whether the job has ended.
    pub fn is_terminal(self) -> bool {
        matches!(self, Self::Succeeded | Self::Failed | Self::Cancelled)
    }
}

/// Settings of a `rollout` job.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
#[schema(default)]
pub struct RolloutSpec {
    /// World kind.
    pub world: crate::WorldKind,
    /// Orchard scenario (orchard worlds only; ignored elsewhere).
    pub scenario: Option<crate::OrchardScenario>,
    /// Episodes to fly.
    #[schema(minimum = 1, maximum = 10_000)]
    pub episodes: usize,
}

impl Default for RolloutSpec {
    fn default() -> Self {
        Self {
            world: crate::WorldKind::Orchard,
            scenario: Some(crate::OrchardScenario::HeadOn),
            episodes: 8,
        }
    }
}

/// Where a job runs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "kebab-case")]
pub enum Executor {
    /// In the server's own process, on its cores.
    #[default]
    Local,
    /// On the Ray cluster the server was started with (`aviary serve --ray-address`): a
    /// Ray job whose driver starts the learner and rollout actors and reports back.
    Ray,
}

impl Executor {
    /// Whether this is the default ([`Executor::Local`]), which specs leave out.
    pub fn is_local(&self) -> bool {
        *self == Executor::Local
    }
}

/// How a job with `"executor": "ray"` uses the cluster.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RayOptions {
    /// Rollout actors flying DAgger rounds in parallel (1-64).
    #[serde(default = "default_rollout_actors")]
    #[schema(minimum = 1, maximum = 64)]
    pub rollout_actors: usize,
    /// Logical CPUs Ray reserves for each actor (the learner and every rollout actor;
    /// fractions share a core), in (0, 64].
    #[serde(default = "default_actor_cpus")]
    #[schema(exclusive_minimum = 0.0, maximum = 64.0)]
    pub actor_cpus: f64,
}

fn default_rollout_actors() -> usize {
    1
}

fn default_actor_cpus() -> f64 {
    1.0
}

impl Default for RayOptions {
    fn default() -> Self {
        Self {
            rollout_actors: default_rollout_actors(),
            actor_cpus: default_actor_cpus(),
        }
    }
}

/// What a client submits to `POST /v1/jobs`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct JobSpec {
    /// The job kind.
    pub kind: JobKind,
    /// Client-chosen id (1-64 of `[A-Za-z0-9_-]`) for idempotent retries: resubmitting the
    /// same spec with the same id returns the existing job.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(pattern = "^[A-Za-z0-9_-]{1,64}$")]
    pub job_id: Option<String>,
    /// Seed of the whole job.
    #[serde(default)]
    pub seed: u64,
    /// The kind's configuration, always a JSON object (`{}` when not given). Orchard kinds: an
    /// `aviary train orchard` config, every field optional (its `seed` is replaced by the
    /// job's); rollouts take none. The OpenAPI document gives each kind's schema.
    #[serde(default)]
    #[schema(value_type = Object)]
    pub config: serde_json::Map<String, serde_json::Value>,
    /// Rollout settings (`rollout` kind).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rollout: Option<RolloutSpec>,
    /// PVN2 kinds: the id of a succeeded PVN2 job to continue from. The new job takes over
    /// its oracle flights and its Stage 1 checkpoint (weights and optimiser state) instead of
    /// training them again, e.g. a `pvn2-sureal` job after a `pvn2-supervised` one; the two
    /// configs must agree on the seed, world, vision, data and Stage 1 networks.
    /// `grounding`: the id of a succeeded grounding job whose networks this one evaluates
    /// unchanged (with the object database as it is now) instead of training its own.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(pattern = "^[A-Za-z0-9_-]{1,64}$")]
    pub start_from: Option<String>,
    /// Where the job runs: `local` (default) or `ray` (orchard kinds, on a server started
    /// with `--ray-address`).
    #[serde(default, skip_serializing_if = "Executor::is_local")]
    pub executor: Executor,
    /// Ray settings (`"executor": "ray"` only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ray: Option<RayOptions>,
}

impl JobSpec {
    /// Checks the spec's own fields (ids, executor and Ray settings, rollout ranges) against
    /// what its kind admits (`rules`, from the server's registry of kinds).
    pub fn validate_basic(&self, rules: &KindRules) -> Result<(), FieldError> {
        let is_id = |id: &str| {
            !id.is_empty()
                && id.len() <= 64
                && id
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
        };
        if let Some(id) = &self.job_id
            && !is_id(id)
        {
            return Err(FieldError::new(
                "job_id",
                "must be 1-64 characters of A-Z, a-z, 0-9, '-' and '_'",
            ));
        }
        match (&self.start_from, rules.start_from) {
            (Some(_), StartFrom::Refused) => {
                return Err(FieldError::new(
                    "start_from",
                    format!("a {} job does not continue from another job", self.kind),
                ));
            }
            (None, StartFrom::Required) => {
                return Err(FieldError::new(
                    "start_from",
                    format!(
                        "a {} job works on another job: give that job's id",
                        self.kind
                    ),
                ));
            }
            (Some(id), _) if !is_id(id) => {
                return Err(FieldError::new(
                    "start_from",
                    "must be a job id: 1-64 characters of A-Z, a-z, 0-9, '-' and '_'",
                ));
            }
            _ => {}
        }
        match (self.executor, &self.ray) {
            (Executor::Local, Some(_)) => {
                return Err(FieldError::new(
                    "ray",
                    "only allowed with \"executor\": \"ray\"",
                ));
            }
            (Executor::Ray, _) if !rules.ray => {
                return Err(FieldError::new(
                    "executor",
                    format!(
                        "\"ray\" does not run {} jobs; they run \"local\"",
                        self.kind
                    ),
                ));
            }
            (Executor::Ray, Some(r)) => {
                if !(1..=64).contains(&r.rollout_actors) {
                    return Err(FieldError::new(
                        "ray.rollout_actors",
                        "must be between 1 and 64",
                    ));
                }
                if !(r.actor_cpus > 0.0 && r.actor_cpus <= 64.0) {
                    return Err(FieldError::new(
                        "ray.actor_cpus",
                        "must be greater than 0 and at most 64",
                    ));
                }
            }
            _ => {}
        }
        match (&self.rollout, rules.rollout) {
            (Some(_), false) => Err(FieldError::new(
                "rollout",
                format!("a {} job takes no rollout settings", self.kind),
            )),
            (Some(r), true) if !(1..=10_000).contains(&r.episodes) => Err(FieldError::new(
                "rollout.episodes",
                "must be between 1 and 10000",
            )),
            _ => Ok(()),
        }
    }
}

/// A job as the server reports it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Job {
    /// Id.
    pub id: String,
    /// Kind.
    pub kind: JobKind,
    /// State.
    pub state: JobState,
    /// The submitted spec.
    pub spec: JobSpec,
    /// Submission time, Unix seconds.
    pub created_at: f64,
    /// Start of the latest run, Unix seconds.
    pub started_at: Option<f64>,
    /// End time, Unix seconds.
    pub finished_at: Option<f64>,
    /// Why it failed.
    pub error: Option<String>,
    /// Progress of the current stage, 0..=1.
    pub progress: f64,
    /// The current stage.
    pub stage: Option<String>,
}

/// Error body of every 4xx/5xx answer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ApiError {
    /// Machine-readable code (`invalid_field`, `not_found`, `unauthorized`, ...).
    pub error: String,
    /// The offending field, where there is one (dotted path).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
    /// Human-readable message.
    pub message: String,
}

/// A page of jobs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct JobList {
    /// The jobs, newest first.
    pub jobs: Vec<Job>,
    /// Total matching jobs.
    pub total: usize,
    /// Offset of the first job returned.
    pub offset: usize,
}

/// A checkpoint of a job.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct CheckpointInfo {
    /// Name (`segmenter`, `student-step-00012000`).
    pub name: String,
    /// Optimizer steps.
    pub step: u64,
    /// Bytes of all its files.
    pub size: u64,
    /// SHA-256 of its `model.safetensors`.
    pub sha256: String,
    /// Creation time, Unix seconds.
    pub created: f64,
    /// Its files (download with `?file=`).
    pub files: Vec<String>,
}

/// One metric point.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct MetricPoint {
    /// Step.
    pub step: u64,
    /// Value.
    pub value: f64,
    /// Unix seconds.
    pub time: f64,
}

/// `GET /v1/jobs/{id}/metrics?name=...`: one metric's history.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct MetricHistory {
    /// The metric's name (`train/loss`, `dagger/success_rate`, ...).
    pub name: String,
    /// Its points in the order they were recorded.
    pub points: Vec<MetricPoint>,
}

/// `GET /v1/jobs/{id}/metrics` without a name: the names recorded so far.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct MetricNames {
    /// Metric names, sorted.
    pub names: Vec<String>,
}

/// A logged episode of a job.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct EpisodeInfo {
    /// Its number (`GET /v1/jobs/{id}/episodes/{n}`).
    pub n: usize,
    /// File name (`000000.mcap`).
    pub file: String,
    /// Size, bytes.
    pub bytes: u64,
}

/// `GET /v1/jobs/{id}/episodes`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct EpisodeList {
    /// The episodes, by number.
    pub episodes: Vec<EpisodeInfo>,
}

/// The answer of `GET /v1/jobs/{id}/metrics`: a history with `?name=`, the names without.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(untagged)]
pub enum MetricAnswer {
    /// `?name=` given.
    History(MetricHistory),
    /// No name: what can be asked for.
    Names(MetricNames),
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(json: serde_json::Value) -> JobSpec {
        serde_json::from_value(json).unwrap_or_else(|e| panic!("{e}"))
    }

    /// What the server's registry says of orchard (`ray`) and other kinds.
    fn rules(json: &serde_json::Value) -> KindRules {
        let kind = json["kind"].as_str().unwrap_or_default();
        KindRules {
            ray: kind.starts_with("orchard-"),
            rollout: kind == "rollout",
            start_from: match kind {
                "pvn2-eval" => StartFrom::Required,
                k if k.starts_with("pvn2-") => StartFrom::Optional,
                _ => StartFrom::Refused,
            },
        }
    }

    fn field(json: serde_json::Value) -> String {
        let rules = rules(&json);
        spec(json)
            .validate_basic(&rules)
            .err()
            .map_or_else(|| "(accepted)".into(), |e| e.field)
    }

    #[test]
    fn start_from_and_rollouts_follow_the_kind() {
        use serde_json::json;
        assert_eq!(
            field(json!({"kind": "pvn2-sureal", "start_from": "a-1"})),
            "(accepted)"
        );
        assert_eq!(field(json!({"kind": "pvn2-sureal"})), "(accepted)");
        assert_eq!(field(json!({"kind": "pvn2-eval"})), "start_from");
        assert_eq!(
            field(json!({"kind": "pvn2-eval", "start_from": "bad id"})),
            "start_from"
        );
        assert_eq!(
            field(json!({"kind": "rollout", "start_from": "a-1"})),
            "start_from"
        );
        assert_eq!(
            field(json!({"kind": "rollout", "rollout": {"episodes": 0}})),
            "rollout.episodes"
        );
        assert_eq!(
            field(json!({"kind": "orchard-dagger", "rollout": {"episodes": 3}})),
            "rollout"
        );
        assert_eq!(field(json!({"kind": "rollout", "job_id": ""})), "job_id");
        assert_eq!(
            spec(json!({"kind": "pvn2-eval", "start_from": "x"})).kind,
            JobKind::new("pvn2-eval")
        );
    }

    #[test]
    fn executors_and_their_ray_settings_are_checked() {
        use serde_json::json;
        let s = spec(json!({"kind": "orchard-dagger"}));
        assert_eq!(s.executor, Executor::Local);
        // The default is left out, so specs stored before executors existed compare equal.
        assert!(serde_json::to_value(&s).is_ok_and(|v| v.get("executor").is_none()));
        assert_eq!(
            field(json!({"kind": "orchard-dagger", "executor": "ray"})),
            "(accepted)"
        );
        assert_eq!(
            field(
                json!({"kind": "orchard-imitation", "executor": "ray", "ray": {"rollout_actors": 4}})
            ),
            "(accepted)"
        );
        assert_eq!(
            field(json!({"kind": "rollout", "executor": "ray"})),
            "executor"
        );
        assert_eq!(
            field(json!({"kind": "pvn2-sureal", "executor": "ray"})),
            "executor"
        );
        assert_eq!(field(json!({"kind": "orchard-dagger", "ray": {}})), "ray");
        assert_eq!(
            field(
                json!({"kind": "orchard-dagger", "executor": "ray", "ray": {"rollout_actors": 0}})
            ),
            "ray.rollout_actors"
        );
        assert_eq!(
            field(json!({"kind": "orchard-dagger", "executor": "ray", "ray": {"actor_cpus": 0.0}})),
            "ray.actor_cpus"
        );
        assert!(
            serde_json::from_value::<JobSpec>(json!({"kind": "orchard-dagger", "executor": "k8s"}))
                .is_err()
        );
    }
}
