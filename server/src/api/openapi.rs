//! The OpenAPI document's finishing touches, applied to what utoipa generates from the
//! handlers' annotations and the types' derives:
//! - `JobSpec` becomes one schema per job kind (`oneOf` with `kind` as the discriminator),
//!   each with its kind's config schema (generated from the config types), so a client knows
//!   every field and the server is no stricter than the document;
//! - the events routes' `text/event-stream` describe each Server-Sent Event (`id`, `data`
//!   holding a `JobEvent`, or a flight's `FlightEvent`, as JSON);
//! - every operation with path, query or header parameters documents its 400 answer, and
//!   those parameters do not admit `null`;
//! - unsigned integers state their exact range (0 ..= 2^64 - 1), which is what serde accepts.

use aviary_proto::events::JobEvent;
use aviary_proto::jobs::StartFrom;
use serde_json::{Value, json};

use crate::jobs::job_kind::{SCHEMAS, schemas_of};
use crate::jobs::kinds::KINDS;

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

/// Replaces the generic `JobSpec` schema with one schema per registered kind (its config's
/// schema, and only the spec fields its rules admit), and lists the kinds in `JobKind`.
fn split_job_spec(doc: &mut Value) {
    let schemas = &mut doc["components"]["schemas"];
    let Some(generic) = schemas.get("JobSpec").cloned() else {
        return;
    };
    let mut one_of = Vec::new();
    let mut mapping = serde_json::Map::new();
    for kind in KINDS {
        let rules = kind.rules();
        let config = kind.config_doc();
        let mut s = generic.clone();
        s["description"] = json!(format!("A `{}` job: {}", kind.name(), kind.summary()));
        s["properties"]["kind"] = json!({"type": "string", "enum": [kind.name()]});
        s["properties"]["config"] = config.schema;
        let mut required = vec!["kind"];
        if let Some(p) = s["properties"].as_object_mut() {
            if !rules.rollout {
                p.remove("rollout");
            }
            if !rules.ray {
                p.remove("ray");
                p.insert(
                    "executor".into(),
                    json!({"type": "string", "enum": ["local"], "description": "Where the job runs: only `local` for this kind."}),
                );
            }
            match rules.start_from {
                StartFrom::Refused => {
                    p.remove("start_from");
                }
                StartFrom::Optional => {}
                StartFrom::Required => required.push("start_from"),
            }
        }
        s["required"] = json!(required);
        s["additionalProperties"] = json!(false);
        let name = pascal_case(kind.name()) + "JobSpec";
        let r = format!("{SCHEMAS}/{name}");
        mapping.insert(kind.name().to_string(), json!(r));
        one_of.push(json!({"$ref": r}));
        schemas[name.as_str()] = s;
        for (name, c) in config.components {
            schemas[name.as_str()] = c;
        }
    }
    schemas["JobSpec"] = json!({
        "description": "What a client submits to `POST /v1/jobs`, one schema per `kind`.",
        "oneOf": one_of,
        "discriminator": {"propertyName": "kind", "mapping": mapping},
    });
    let names: Vec<&str> = KINDS.iter().map(|k| k.name()).collect();
    schemas["JobKind"] = json!({
        "type": "string",
        "enum": names,
        "description": "A job kind (the server's registry of kinds; each kind's spec is its `<Kind>JobSpec` schema).",
    });
}

/// One event-stream route as the document describes it.
struct Stream {
    /// The route (`/v1/jobs/{id}/events`).
    route: &'static str,
    /// The enum of its events' `data` (`JobEvent`).
    events: &'static str,
    /// Before each variant's component name (`Flight` -> `FlightDecisionEvent`).
    prefix: &'static str,
    /// The component of one Server-Sent Event.
    sse: &'static str,
    /// What one event of the stream is.
    description: &'static str,
    /// What its `id` counts.
    id: &'static str,
}

/// Documents the events routes' streams event by event: each stream's body is a sequence of
/// Server-Sent Events whose `data` holds one event enum's JSON.
fn describe_events(doc: &mut Value) {
    {
        let schemas = &mut doc["components"]["schemas"];
        for (name, s) in schemas_of::<JobEvent>() {
            schemas[name.as_str()] = s;
        }
        for (name, s) in schemas_of::<aviary_proto::flights::FlightEvent>() {
            schemas[name.as_str()] = s;
        }
    }
    let streams = [
        Stream {
            route: "/v1/jobs/{id}/events",
            events: "JobEvent",
            prefix: "",
            sse: "ServerSentEvent",
            description: "One Server-Sent Event of a job's stream (the stream's body is a sequence of these; it ends after the job's terminal `state` event).",
            id: "The event's sequence number in the job (send it back as `Last-Event-ID` to resume).",
        },
        Stream {
            route: "/v1/flights/{id}/events",
            events: "FlightEvent",
            prefix: "Flight",
            sse: "FlightServerSentEvent",
            description: "One Server-Sent Event of a flight's stream: its decisions in order, then its summary (or error), after which the stream ends.",
            id: "The event's number in the flight, from 0 (send it back as `Last-Event-ID` to resume).",
        },
    ];
    for s in streams {
        let schemas = &mut doc["components"]["schemas"];
        name_event_variants(schemas, s.events, s.prefix);
        schemas[s.sse] = json!({
            "description": s.description,
            "type": "object",
            "required": ["id", "data"],
            "properties": {
                "id": {"type": "string", "pattern": "^[0-9]+$", "description": s.id},
                "event": {"type": "string", "enum": ["message"], "description": "Always the default event type."},
                "data": {
                    "type": "string",
                    "contentMediaType": "application/json",
                    "contentSchema": {"$ref": format!("{SCHEMAS}/{}", s.events)},
                    "description": format!("A `{}` as JSON.", s.events)
                }
            }
        });
        doc["paths"][s.route]["get"]["responses"]["200"]["content"] = json!({
            "text/event-stream": {"schema": {"$ref": format!("{SCHEMAS}/{}", s.sse)}}
        });
    }
}

/// The `type` tag of one variant of an internally tagged enum's schema (on the variant, or on
/// one of its `allOf` parts for a variant that wraps a struct).
fn variant_tag(v: &Value) -> Option<String> {
    let own = v["properties"]["type"]["enum"][0]
        .as_str()
        .map(str::to_string);
    own.or_else(|| {
        v["allOf"].as_array()?.iter().find_map(|p| {
            p["properties"]["type"]["enum"][0]
                .as_str()
                .map(str::to_string)
        })
    })
}

/// Gives each variant of the event enum `root` a component of its own (`StateEvent`,
/// `MetricEvent`, ...; `prefix` before each name) with `type` as the discriminator, so
/// generated clients get one named class per event.
fn name_event_variants(schemas: &mut Value, root: &str, prefix: &str) {
    let Some(variants) = schemas[root]["oneOf"].as_array().cloned() else {
        return;
    };
    let mut refs = Vec::new();
    let mut mapping = serde_json::Map::new();
    for v in variants {
        let Some(tag) = variant_tag(&v) else {
            continue;
        };
        let name = format!("{prefix}{}Event", pascal_case(&tag));
        let r = format!("{SCHEMAS}/{name}");
        refs.push(json!({"$ref": r}));
        mapping.insert(tag, json!(r));
        schemas[name.as_str()] = v;
    }
    schemas[root]["oneOf"] = Value::Array(refs);
    schemas[root]["discriminator"] = json!({"propertyName": "type", "mapping": mapping});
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
