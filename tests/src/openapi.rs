//! Checking a server's answers against its own `/openapi.json`: the operation must be
//! documented, the status must be one of its documented responses, and a JSON body must
//! validate against the documented schema (the subset of JSON Schema utoipa emits: `$ref`,
//! `type` (one or several), `properties`/`required`, `items`, `enum`, `oneOf`/`anyOf`/`allOf`).

use serde_json::Value;

use crate::server::{Response, Server};

/// A server's OpenAPI document.
pub struct Spec(pub Value);

fn resolve<'a>(root: &'a Value, schema: &'a Value) -> &'a Value {
    match schema["$ref"].as_str() {
        Some(r) => r
            .strip_prefix("#/")
            .map_or(&Value::Null, |p| p.split('/').fold(root, |v, k| &v[k])),
        None => schema,
    }
}

fn type_matches(t: &str, v: &Value) -> bool {
    match t {
        "object" => v.is_object(),
        "array" => v.is_array(),
        "string" => v.is_string(),
        "integer" => v.is_i64() || v.is_u64(),
        "number" => v.is_number(),
        "boolean" => v.is_boolean(),
        "null" => v.is_null(),
        _ => true,
    }
}

/// Checks `v` against `schema`; the error names the JSON path.
pub fn validate(root: &Value, schema: &Value, v: &Value, at: &str) -> Result<(), String> {
    let schema = resolve(root, schema);
    if schema.is_null() {
        return Err(format!("{at}: unresolvable schema"));
    }
    if let Some(all) = schema["allOf"].as_array() {
        for s in all {
            validate(root, s, v, at)?;
        }
    }
    for key in ["oneOf", "anyOf"] {
        if let Some(any) = schema[key].as_array()
            && !any.iter().any(|s| validate(root, s, v, at).is_ok())
        {
            return Err(format!("{at}: {v} matches none of {key}"));
        }
    }
    match &schema["type"] {
        Value::String(t) if !type_matches(t, v) => {
            return Err(format!("{at}: expected {t}, got {v}"));
        }
        Value::Array(ts) if !ts.iter().any(|t| type_matches(t.as_str().unwrap_or(""), v)) => {
            return Err(format!("{at}: expected one of {ts:?}, got {v}"));
        }
        _ => {}
    }
    if let Some(e) = schema["enum"].as_array()
        && !e.contains(v)
    {
        return Err(format!("{at}: {v} is not one of {e:?}"));
    }
    if let Some(obj) = v.as_object() {
        for r in schema["required"].as_array().into_iter().flatten() {
            let k = r.as_str().unwrap_or("");
            if !obj.contains_key(k) {
                return Err(format!("{at}: missing required {k:?}"));
            }
        }
        if let Some(props) = schema["properties"].as_object() {
            for (k, s) in props {
                if let Some(x) = obj.get(k) {
                    validate(root, s, x, &format!("{at}.{k}"))?;
                }
            }
        }
    }
    if let (Some(items), Some(arr)) = (schema.get("items"), v.as_array()) {
        for (i, x) in arr.iter().enumerate() {
            validate(root, items, x, &format!("{at}[{i}]"))?;
        }
    }
    Ok(())
}

impl Spec {
    /// `GET /openapi.json` of `server`.
    pub fn fetch(server: &Server) -> Spec {
        let r = crate::server::request(&server.addr, "GET", "/openapi.json", None, &[], None);
        assert_eq!(r.status, 200);
        let doc = r.json();
        assert!(doc["openapi"].is_string(), "not an OpenAPI document");
        Spec(doc)
    }

    /// Every documented `(METHOD, path)`.
    pub fn operations(&self) -> Vec<(String, String)> {
        let mut out = Vec::new();
        for (path, item) in self.0["paths"].as_object().into_iter().flatten() {
            for m in ["get", "post", "put", "delete", "patch"] {
                if item.get(m).is_some() {
                    out.push((m.to_uppercase(), path.clone()));
                }
            }
        }
        out.sort();
        out
    }

    /// Panics unless `r`, the answer to `method template` (a documented path such as
    /// `/v1/jobs/{id}`), is documented and matches its schema.
    pub fn check(&self, method: &str, template: &str, r: &Response) {
        let op = &self.0["paths"][template][method.to_lowercase()];
        assert!(op.is_object(), "{method} {template} is not documented");
        let doc = &op["responses"][r.status.to_string()];
        assert!(
            doc.is_object(),
            "{method} {template} answered {} which is not documented (documented: {:?})",
            r.status,
            op["responses"]
                .as_object()
                .map(|m| m.keys().collect::<Vec<_>>())
        );
        let Some(content) = doc["content"].as_object() else {
            return;
        };
        let ctype = r.header("content-type").unwrap_or("");
        let (media, body_doc) = content
            .iter()
            .find(|(m, _)| ctype.starts_with(m.as_str()))
            .unwrap_or_else(|| {
                panic!(
                    "{method} {template} {}: content-type {ctype:?} not among {:?}",
                    r.status,
                    content.keys().collect::<Vec<_>>()
                )
            });
        if media == "application/json" {
            let v: Value = serde_json::from_slice(&r.body)
                .unwrap_or_else(|e| panic!("{method} {template}: body is not JSON: {e}"));
            if let Err(e) = validate(&self.0, &body_doc["schema"], &v, "body") {
                panic!("{method} {template} {}: {e}\nbody: {v}", r.status);
            }
        }
    }
}
