//! Path and query extractors whose rejections are the API's JSON error (400 naming the
//! parameter), instead of axum's plain-text defaults, so every answer matches the OpenAPI
//! document.

use aviary_proto::jobs::ApiError;
use axum::extract::FromRequestParts;
use axum::extract::path::ErrorKind;
use axum::extract::rejection::PathRejection;
use axum::http::StatusCode;
use axum::http::request::Parts;
use serde::de::DeserializeOwned;

use super::error::Error;

/// A 400 naming the bad parameter.
pub fn bad_parameter(field: &str, message: impl Into<String>) -> Error {
    Error {
        status: StatusCode::BAD_REQUEST,
        body: ApiError {
            error: "invalid_parameter".into(),
            field: (!field.is_empty()).then(|| field.to_string()),
            message: message.into(),
        },
    }
}

/// Path parameters (a struct with one field per `{name}` in the route).
#[derive(Debug)]
pub struct ApiPath<T>(pub T);

impl<S, T> FromRequestParts<S> for ApiPath<T>
where
    T: DeserializeOwned + Send,
    S: Send + Sync,
{
    type Rejection = Error;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, Error> {
        match axum::extract::Path::<T>::from_request_parts(parts, state).await {
            Ok(axum::extract::Path(v)) => Ok(ApiPath(v)),
            Err(PathRejection::FailedToDeserializePathParams(e)) => {
                let message = e.body_text();
                Err(match e.into_kind() {
                    ErrorKind::ParseErrorAtKey {
                        key,
                        value,
                        expected_type,
                    } => bad_parameter(
                        &key,
                        format!("{value:?} is not a valid {}", plain_type(expected_type)),
                    ),
                    ErrorKind::InvalidUtf8InPathParam { key } => {
                        bad_parameter(&key, "is not valid UTF-8 once percent-decoded")
                    }
                    ErrorKind::DeserializeError { key, message, .. } => {
                        bad_parameter(&key, message)
                    }
                    _ => bad_parameter("", message),
                })
            }
            Err(e) => Err(bad_parameter("", e.body_text())),
        }
    }
}

/// Query parameters; unknown ones are ignored, as HTTP clients and caches add their own.
#[derive(Debug)]
pub struct ApiQuery<T>(pub T);

impl<S, T> FromRequestParts<S> for ApiQuery<T>
where
    T: DeserializeOwned + Send,
    S: Send + Sync,
{
    type Rejection = Error;

    async fn from_request_parts(parts: &mut Parts, _state: &S) -> Result<Self, Error> {
        let query = parts.uri.query().unwrap_or_default();
        let de = serde_urlencoded::Deserializer::new(form_urlencoded_parse(query));
        serde_path_to_error::deserialize(de)
            .map(ApiQuery)
            .map_err(|e| {
                let field = e.path().to_string();
                let field = if field == "." { String::new() } else { field };
                bad_parameter(&field, e.into_inner().to_string())
            })
    }
}

fn form_urlencoded_parse(query: &str) -> form_urlencoded::Parse<'_> {
    form_urlencoded::parse(query.as_bytes())
}

/// Rust type names as an API user reads them.
fn plain_type(t: &str) -> &str {
    match t {
        "usize" | "u64" | "u32" | "u16" | "u8" => "non-negative integer",
        "isize" | "i64" | "i32" => "integer",
        "f64" | "f32" => "number",
        "alloc::string::String" | "&str" => "string",
        other => other,
    }
}
