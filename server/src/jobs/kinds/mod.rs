//! The registry of job kinds: every kind the server runs, one file each (`kinds/<file>.rs`,
//! implementing [`JobKindDef`]), listed once in [`registry!`] below. Submission
//! ([`parse_spec`], [`check_start`]), the scheduler ([`run`]), the OpenAPI document and the
//! CLI read the kinds from [`KINDS`]; adding a kind is one new file and one line here.

use aviary_proto::FieldError;
use aviary_proto::jobs::{Executor, Job, JobSpec};

use super::hub::JobContext;
use super::job_error::JobError;
use super::job_kind::{JobKindDef, field_error};

/// Declares each kind's file and lists its kinds (a file may hold several, e.g. orchard's
/// two), in the order the OpenAPI document gives them.
macro_rules! registry {
    ($($file:ident => [$($kind:ident),+ $(,)?]),+ $(,)?) => {
        $(pub mod $file;)+

        /// Every job kind the server runs.
        pub static KINDS: &[&dyn JobKindDef] = &[$($(&$file::$kind),+),+];
    };
}

registry! {
    rollout => [Rollout],
    orchard => [IMITATION, DAGGER],
    pvn2 => [SUPERVISED, SUREAL],
    grounding => [Grounding],
    pvn2_eval => [Pvn2Eval],
}

/// The kind a spec names, or an error naming `kind` that lists the kinds there are.
pub fn find(kind: &str) -> Result<&'static dyn JobKindDef, FieldError> {
    KINDS
        .iter()
        .copied()
        .find(|k| k.name() == kind)
        .ok_or_else(|| {
            let names: Vec<&str> = KINDS.iter().map(|k| k.name()).collect();
            FieldError::new(
                "kind",
                format!("unknown kind {kind:?}; the kinds are {}", names.join(", ")),
            )
        })
}

/// Parses and checks a submitted spec (what `POST /v1/jobs` answers 422 for): the spec's own
/// fields against what its kind admits, then its kind's config, naming the first bad field.
pub fn parse_spec(value: &serde_json::Value) -> Result<JobSpec, FieldError> {
    let spec: JobSpec = serde_path_to_error::deserialize(value).map_err(|e| field_error("", e))?;
    let kind = find(spec.kind.as_str())?;
    spec.validate_basic(&kind.rules())?;
    kind.check_config(&spec)?;
    Ok(spec)
}

/// Checks a stored spec fully.
pub fn validate(spec: &JobSpec) -> Result<(), FieldError> {
    let value = serde_json::to_value(spec).map_err(|e| FieldError::new("", e.to_string()))?;
    parse_spec(&value).map(|_| ())
}

/// Checks that `spec`'s `start_from` names a job its kind can start from: `start` is that
/// job as stored (`None`: no such job). Errors name `start_from`.
pub fn check_start(spec: &JobSpec, start: Option<&Job>) -> Result<(), FieldError> {
    let Some(id) = &spec.start_from else {
        return Ok(());
    };
    let start =
        start.ok_or_else(|| FieldError::new("start_from", format!("there is no job {id:?}")))?;
    find(spec.kind.as_str())?.check_start(spec, start)
}

/// Runs the job of `ctx` to completion (or cancellation): on the Ray cluster for
/// `"executor": "ray"` (kinds whose rules admit it), otherwise by its kind.
pub fn run(ctx: &JobContext) -> Result<(), JobError> {
    let kind = find(ctx.job.spec.kind.as_str())?;
    std::fs::create_dir_all(&ctx.dir)
        .map_err(|e| JobError::Failed(format!("{}: {e}", ctx.dir.display())))?;
    if ctx.job.spec.executor == Executor::Ray {
        let Some(cluster) = ctx.hub.ray.get() else {
            return Err(JobError::Failed(
                "this job runs on Ray, but the server was started without --ray-address".into(),
            ));
        };
        return super::ray_executor::run(ctx, cluster);
    }
    kind.run(ctx)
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
        let mut shown = std::collections::BTreeSet::new();
        for entry in std::fs::read_dir(&dir).unwrap_or_else(|e| panic!("{dir:?}: {e}")) {
            let path = entry.map(|e| e.path()).unwrap_or_default();
            if path.extension().is_none_or(|x| x != "json") {
                continue;
            }
            let text = std::fs::read_to_string(&path).unwrap_or_default();
            let value: serde_json::Value = serde_json::from_str(&text).unwrap_or_default();
            let spec = parse_spec(&value);
            assert!(spec.is_ok(), "{path:?}: {spec:?}");
            if let Ok(s) = spec {
                shown.insert(s.kind.as_str().to_string());
            }
            n += 1;
        }
        assert!(n >= 10, "{n} example specs");
        for kind in KINDS {
            assert!(
                shown.contains(kind.name()),
                "no example spec of kind {} in examples/jobs/",
                kind.name()
            );
        }
    }

    #[test]
    fn kind_names_are_unique_and_unknown_kinds_list_them() {
        let names: std::collections::BTreeSet<&str> = KINDS.iter().map(|k| k.name()).collect();
        assert_eq!(names.len(), KINDS.len(), "a kind registered twice");
        let e = parse_spec(&serde_json::json!({"kind": "juggling"})).err();
        let e = e.map(|e| (e.field, e.problem.contains("orchard-dagger")));
        assert_eq!(e, Some(("kind".to_string(), true)));
    }

    #[test]
    fn no_two_kinds_name_different_config_schemas_alike() {
        // The OpenAPI document holds every kind's components side by side: one name, one
        // schema (two kinds may share a component, as orchard's two and PVN2's two do).
        let mut seen: std::collections::BTreeMap<String, (serde_json::Value, &str)> =
            std::collections::BTreeMap::new();
        for kind in KINDS {
            for (name, schema) in kind.config_doc().components {
                if let Some((other, by)) = seen.get(&name) {
                    assert_eq!(
                        other,
                        &schema,
                        "component {name}: {} and {by} mean different schemas",
                        kind.name()
                    );
                }
                seen.insert(name, (schema, kind.name()));
            }
        }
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
        let cfg = spec.and_then(|s| orchard::config(&s).map_err(|e| e.field));
        assert_eq!(cfg.map(|c| c.dagger.synchronous), Ok(false));
        // Local jobs keep the default, synchronous DAgger.
        let local = serde_json::json!({"kind": "orchard-dagger"});
        let cfg = parse_spec(&local).and_then(|s| orchard::config(&s));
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
