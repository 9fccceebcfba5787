//! The OpenAPI document's finishing touches, applied to what utoipa generates from the
//! handlers' annotations and the types' derives:
//! - `JobSpec` becomes one schema per job kind (`oneOf` with `kind` as the discriminator),
//!   each with its kind's config schema (generated from the config types), so a client knows
//!   every field and the server is no stricter than the document;
//! - the events route's `text/event-stream` describes each Server-Sent Event (`id`, `data`
//!   holding a `JobEvent` as JSON);
//! - every operation with path, query or header parameters documents its 400 answer, and
//!   those parameters do not admit `null`;
//! - unsigned integers state their exact range (0 ..= 2^64 - 1), which is what serde accepts.

use aviary_learners::grounding::job_config::GroundingJobConfig;
use aviary_learners::orchard::OrchardTrainConfig;
use aviary_learners::pvn::config::Pvn2TrainConfig;
use aviary_proto::events::JobEvent;
use aviary_proto::jobs::JobKind;
use serde_json::{Value, json};
use utoipa::openapi::{RefOr, schema::Schema};

const SCHEMAS: &str = "#/components/schemas";

/// The schemas utoipa generates for `T` and everything it refers to, as JSON.
fn schemas_of<T: utoipa::ToSchema>() -> Vec<(String, Value)> {
    let mut v: Vec<(String, RefOr<Schema>)> = Vec::new();
    T::schemas(&mut v);
    v.push((T::name().into_owned(), T::schema()));
    v.into_iter()
        .map(|(name, s)| (name, serde_json::to_value(s).unwrap_or(Value::Null)))
        .collect()
}

/// The config schema (a `$ref` or an inline schema) of one job kind.
fn config_schema(kind: JobKind) -> Value {
    match kind {
        JobKind::OrchardImitation | JobKind::OrchardDagger => json!({
            "$ref": format!("{SCHEMAS}/{}", <OrchardTrainConfig as utoipa::ToSchema>::name()),
            "description": "An `aviary train orchard` config (examples/orchard.json); every field is optional and defaults as shown. The job's `seed` replaces the config's; `orchard-imitation` switches DAgger off. Sizes must agree across fields: the segmenter's input is the rendered frame (`vision.intrinsics`), the student's the frame pooled by `downsample` (422 naming the field otherwise)."
        }),
        JobKind::Pvn2Supervised => json!({
            "$ref": format!("{SCHEMAS}/{}", <Pvn2TrainConfig as utoipa::ToSchema>::name()),
            "description": "An `aviary train pvn2` config (examples/jobs/pvn2-supervised.json); every field is optional and defaults as shown. The job's `seed` replaces the config's; `data.instructions` is refused (jobs fly generated instructions). `\"grounding\": \"few-shot\"` trains the few-shot PVN2: the job first trains its grounding networks (`few_shot.train`, whose image size must be the `vision` size; `few_shot.models` is refused) and grounds every frame through the built-in object database; it trains without SuReAL for now (`\"method\": \"sureal\"` with it is 422 naming `config.method`). Sizes must agree across fields: `stage1.lingunet.input_channels` = `stage1.feature_channels` + 3 (+ 6 with `stage1.grounding_map`), `stage1.lingunet.size` = `stage1.ego_cells` (a multiple of 2^levels), `stage1.lingunet.text` = `stage1.embedding`; frame width and height (`vision.intrinsics`) multiples of 4 (422 naming the field otherwise)."
        }),
        JobKind::Pvn2Sureal => json!({
            "allOf": [
                {"$ref": format!("{SCHEMAS}/{}", <Pvn2TrainConfig as utoipa::ToSchema>::name())},
                {"type": "object", "properties": {"method": {"type": "string", "enum": ["sureal"]}}}
            ],
            "description": "An `aviary train pvn2` config (examples/jobs/pvn2-sureal.json) whose `method` is SuReAL (leave it out or say \"sureal\"; anything else is 422); `sureal` holds its settings. Otherwise as for `pvn2-supervised`: every field optional, the job's `seed` replaces the config's, `data.instructions` is refused, and sizes must agree across fields. `\"grounding\": \"few-shot\"` is refused (422 naming `config.grounding`): few-shot PVN2 trains in `pvn2-supervised` jobs."
        }),
        JobKind::Grounding => json!({
            "$ref": format!("{SCHEMAS}/{}", <GroundingJobConfig as utoipa::ToSchema>::name()),
            "description": "A grounding job's config (examples/jobs/grounding.json); every field is optional and defaults as shown. The job's `seed` replaces `train.seed`. With `start_from` (a succeeded grounding job) `train` is not used: that job's networks are evaluated unchanged. The evaluation uses the server's object database as it is when the job runs (`GET /v1/objects`); objects of `landmarks` it does not hold are not asked about."
        }),
        JobKind::Rollout => json!({
            "type": "object",
            "additionalProperties": false,
            "maxProperties": 0,
            "description": "Rollouts take no config (`{}`); their settings are in `rollout`."
        }),
    }
}

/// `orchard-dagger` -> `OrchardDagger`: schema names from JSON spellings.
fn pascal_case(kebab: &str) -> String {
    let mut name = String::new();
    for part in kebab.split('-') {
        let mut c = part.chars();
        if let Some(f) = c.next() {
            name.extend(f.to_uppercase());
            name.push_str(c.as_str());
        }
    }
    name
}

fn kind_schema_name(kind: JobKind) -> String {
    pascal_case(kind.as_str()) + "JobSpec"
}

/// Replaces the generic `JobSpec` schema with one schema per kind.
fn split_job_spec(doc: &mut Value) {
    let schemas = &mut doc["components"]["schemas"];
    let Some(generic) = schemas.get("JobSpec").cloned() else {
        return;
    };
    let kinds = [
        JobKind::Rollout,
        JobKind::OrchardImitation,
        JobKind::OrchardDagger,
        JobKind::Pvn2Supervised,
        JobKind::Pvn2Sureal,
        JobKind::Grounding,
    ];
    let mut one_of = Vec::new();
    let mut mapping = serde_json::Map::new();
    for kind in kinds {
        let mut s = generic.clone();
        s["description"] = json!(format!(
            "A `{}` job: {}",
            kind.as_str(),
            kind_description(kind)
        ));
        s["properties"]["kind"] = json!({"type": "string", "enum": [kind.as_str()]});
        s["properties"]["config"] = config_schema(kind);
        if kind != JobKind::Rollout
            && let Some(p) = s["properties"].as_object_mut()
        {
            p.remove("rollout");
        }
        s["required"] = json!(["kind"]);
        s["additionalProperties"] = json!(false);
        let name = kind_schema_name(kind);
        let r = format!("{SCHEMAS}/{name}");
        mapping.insert(kind.as_str().to_string(), json!(r));
        one_of.push(json!({"$ref": r}));
        schemas[name.as_str()] = s;
    }
    schemas["JobSpec"] = json!({
        "description": "What a client submits to `POST /v1/jobs`, one schema per `kind`.",
        "oneOf": one_of,
        "discriminator": {"propertyName": "kind", "mapping": mapping},
    });
    for (name, s) in schemas_of::<OrchardTrainConfig>()
        .into_iter()
        .chain(schemas_of::<Pvn2TrainConfig>())
        .chain(schemas_of::<GroundingJobConfig>())
    {
        schemas[name.as_str()] = s;
    }
}

fn kind_description(kind: JobKind) -> &'static str {
    match kind {
        JobKind::Rollout => "flies `rollout.episodes` expert episodes and logs each one.",
        JobKind::OrchardImitation => {
            "the orchard learner without DAgger (teacher data, segmenter, imitation, evaluation)."
        }
        JobKind::OrchardDagger => "the orchard learner with asynchronous DAgger after imitation.",
        JobKind::Pvn2Supervised => {
            "PVN2 instruction following trained by supervision (oracle flights, Stage 1 visitation prediction, Stage 2 by behaviour cloning, closed-loop evaluation against the oracle and the instruction-blind baseline)."
        }
        JobKind::Grounding => {
            "few-shot object grounding: the objectness segmenter and the crop and phrase embeddings trained on AR frames of the training objects (or taken unchanged from the `start_from` grounding job), then evaluated with the server's object database on AR frames (`eval/proposal_recall`, `eval/mask_iou`, `eval/alignment_accuracy`) and along rendered instruction flights (`flights/reference_accuracy`, `flights/in_view_accuracy`), which are logged with `/grounding/masks`, `/grounding/map` and `/grounding/references`. The result names the database snapshot it used and the networks' file checksums."
        }
        JobKind::Pvn2Sureal => {
            "PVN2 trained by SuReAL: the supervised stages, then Stage 1 by supervision on the oracle data plus the states the RL side visits and Stage 2 by PPO on intrinsic rewards, concurrently; closed-loop evaluation as for pvn2-supervised. Streams RL metrics (`rl/mean_return`, `rl/success`, `rl/policy_loss`, `rl/value_loss`, `rl/entropy`, `rl/approx_kl`, `rl/reward/<component>`)."
        }
    }
}

/// Documents the events route's stream event by event.
fn describe_events(doc: &mut Value) {
    let schemas = &mut doc["components"]["schemas"];
    for (name, s) in schemas_of::<JobEvent>() {
        schemas[name.as_str()] = s;
    }
    name_event_variants(schemas);
    schemas["ServerSentEvent"] = json!({
        "description": "One Server-Sent Event of a job's stream (the stream's body is a sequence of these; it ends after the job's terminal `state` event).",
        "type": "object",
        "required": ["id", "data"],
        "properties": {
            "id": {"type": "string", "pattern": "^[0-9]+$", "description": "The event's sequence number in the job (send it back as `Last-Event-ID` to resume)."},
            "event": {"type": "string", "enum": ["message"], "description": "Always the default event type."},
            "data": {
                "type": "string",
                "contentMediaType": "application/json",
                "contentSchema": {"$ref": format!("{SCHEMAS}/JobEvent")},
                "description": "A `JobEvent` as JSON."
            }
        }
    });
    let ok = &mut doc["paths"]["/v1/jobs/{id}/events"]["get"]["responses"]["200"];
    ok["content"] = json!({
        "text/event-stream": {"schema": {"$ref": format!("{SCHEMAS}/ServerSentEvent")}}
    });
}

/// Gives each `JobEvent` variant a component of its own (`StateEvent`, `MetricEvent`, ...)
/// with `type` as the discriminator, so generated clients get one named class per event.
fn name_event_variants(schemas: &mut Value) {
    let Some(variants) = schemas["JobEvent"]["oneOf"].as_array().cloned() else {
        return;
    };
    let mut refs = Vec::new();
    let mut mapping = serde_json::Map::new();
    for v in variants {
        let Some(tag) = v["properties"]["type"]["enum"][0]
            .as_str()
            .map(str::to_string)
        else {
            continue;
        };
        let name = pascal_case(&tag) + "Event";
        let r = format!("{SCHEMAS}/{name}");
        refs.push(json!({"$ref": r}));
        mapping.insert(tag, json!(r));
        schemas[name.as_str()] = v;
    }
    schemas["JobEvent"]["oneOf"] = Value::Array(refs);
    schemas["JobEvent"]["discriminator"] = json!({"propertyName": "type", "mapping": mapping});
}

/// Adds the 400 answer to every operation that takes parameters and lacks one.
fn document_parameter_errors(doc: &mut Value) {
    let Some(paths) = doc["paths"].as_object_mut() else {
        return;
    };
    for item in paths.values_mut() {
        let Some(item) = item.as_object_mut() else {
            continue;
        };
        for op in item.values_mut() {
            let has_params = op["parameters"].as_array().is_some_and(|p| !p.is_empty());
            if !has_params || op["responses"].get("400").is_some() {
                continue;
            }
            op["responses"]["400"] = json!({
                "description": "A path, query or header parameter is malformed (named in `field`)",
                "content": {"application/json": {"schema": {"$ref": format!("{SCHEMAS}/ApiError")}}}
            });
        }
    }
}

/// States the exact range of unsigned integers. utoipa writes Rust's `u64` as `format: int64`
/// (whose range ends at 2^63 - 1) and `usize` with no upper bound, while serde accepts exactly
/// 0 ..= 2^64 - 1 for both on 64-bit machines: the document now says so.
fn unsigned_ranges(v: &mut Value) {
    match v {
        Value::Object(o) => {
            let integer = match o.get("type") {
                Some(Value::String(t)) => t == "integer",
                Some(Value::Array(ts)) => ts.iter().any(|t| t == "integer"),
                _ => false,
            };
            let unsigned = o
                .get("minimum")
                .and_then(Value::as_f64)
                .is_some_and(|m| m >= 0.0);
            let wide = matches!(
                o.get("format").and_then(Value::as_str),
                None | Some("int64")
            );
            if integer && unsigned && wide && !o.contains_key("maximum") {
                o.remove("format");
                o.insert("maximum".into(), json!(u64::MAX));
            }
            for x in o.values_mut() {
                unsigned_ranges(x);
            }
        }
        Value::Array(a) => a.iter_mut().for_each(unsigned_ranges),
        _ => {}
    }
}

/// Path, query and header parameters are text: an absent one is how a client says "none", so
/// their schemas do not admit `null` (which a client would send as the string "null").
fn parameters_are_not_null(doc: &mut Value) {
    let Some(paths) = doc["paths"].as_object_mut() else {
        return;
    };
    for op in paths
        .values_mut()
        .filter_map(Value::as_object_mut)
        .flat_map(|i| i.values_mut())
    {
        let Some(params) = op.get_mut("parameters").and_then(Value::as_array_mut) else {
            continue;
        };
        for p in params {
            if let Some(Value::Array(types)) = p["schema"].get_mut("type") {
                types.retain(|t| t != "null");
                if types.len() == 1 {
                    let t = types[0].clone();
                    p["schema"]["type"] = t;
                }
            }
        }
    }
}

/// The finished document.
pub fn finish(doc: utoipa::openapi::OpenApi) -> Value {
    let mut v = serde_json::to_value(doc).unwrap_or(Value::Null);
    split_job_spec(&mut v);
    describe_events(&mut v);
    document_parameter_errors(&mut v);
    parameters_are_not_null(&mut v);
    unsigned_ranges(&mut v);
    object_upload_rules(&mut v);
    v
}

/// States the object upload form's per-field rules in its schema (utoipa cannot put them on
/// a multipart form's repeated fields): the name's pattern and length, the counts of phrases
/// and images, each phrase's length and characters. What no schema can state is in the
/// route's description: images must decode as PNG or JPEG, and phrases must differ once
/// normalised.
fn object_upload_rules(v: &mut Value) {
    use aviary_sim::object_database::{
        MAX_IMAGES, MAX_NAME_BYTES, MAX_PHRASE_CHARS, MAX_PHRASES, MIN_IMAGES, MIN_PHRASES,
    };
    let Some(schema) = v.pointer_mut("/components/schemas/ObjectUpload") else {
        return;
    };
    // Control characters are C0, DEL and C1 (Rust's char::is_control).
    let no_control = "\\x00-\\x1f\\x7f-\\x9f";
    *schema = json!({
        "type": "object",
        "description": schema.get("description").cloned().unwrap_or(Value::Null),
        "required": ["name", "phrase", "image"],
        "additionalProperties": false,
        "properties": {
            "name": {
                "type": "string",
                "description": "Object name: lower-case letters, digits and single hyphens, starting with a letter.",
                "minLength": 1,
                "maxLength": MAX_NAME_BYTES,
                "pattern": "^[a-z][a-z0-9]*(-[a-z0-9]+)*$"
            },
            "phrase": {
                "type": "array",
                "description": "Referring phrases (`the red pagoda`), one form field each; stored trimmed, lower-cased and with single spaces, and they must differ once so.",
                "minItems": MIN_PHRASES,
                "maxItems": MAX_PHRASES,
                "items": {
                    "type": "string",
                    "minLength": 1,
                    "maxLength": MAX_PHRASE_CHARS,
                    "pattern": format!("^[^{no_control}]*[^\\s{no_control}][^{no_control}]*$")
                }
            },
            "image": {
                "type": "array",
                "description": "PNG or JPEG files showing the object (each resized to a 32 x 32 crop), one form field each.",
                "minItems": MIN_IMAGES,
                "maxItems": MAX_IMAGES,
                "items": {"type": "string", "format": "binary"}
            }
        }
    });
}

/// Rewrites numbers with no fractional part (`3.0`) as integers, recursively. JSON Schema's
/// `integer` admits them, and serde's integer fields do not: normalising a submitted body first
/// makes the server accept what its document does (float fields still read integers).
pub fn integral_floats_as_integers(v: &mut Value) {
    match v {
        Value::Number(n) if n.is_f64() => {
            if let Some(f) = n.as_f64()
                && f.fract() == 0.0
            {
                if (0.0..18_446_744_073_709_551_616.0).contains(&f) {
                    *v = json!(f as u64);
                } else if (-9_223_372_036_854_775_808.0..0.0).contains(&f) {
                    *v = json!(f as i64);
                }
            }
        }
        Value::Object(o) => o.values_mut().for_each(integral_floats_as_integers),
        Value::Array(a) => a.iter_mut().for_each(integral_floats_as_integers),
        _ => {}
    }
}
