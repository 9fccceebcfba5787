//! JSON error answers: every 4xx/5xx body is an [`aviary_proto::jobs::ApiError`].

use aviary_proto::FieldError;
use aviary_proto::jobs::ApiError;
use axum::Json;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};

/// An error answer.
#[derive(Debug)]
pub struct Error {
    /// HTTP status.
    pub status: StatusCode,
    /// Body.
    pub body: ApiError,
}

impl Error {
    /// An error with a code and message.
    pub fn new(status: StatusCode, code: &str, message: impl Into<String>) -> Self {
        Self {
            status,
            body: ApiError {
                error: code.to_string(),
                field: None,
                message: message.into(),
            },
        }
    }

    /// 422 naming a field.
    pub fn field(e: FieldError) -> Self {
        Self {
            status: StatusCode::UNPROCESSABLE_ENTITY,
            body: ApiError {
                error: "invalid_field".into(),
                field: Some(e.field),
                message: e.problem,
            },
        }
    }

    /// 404 for a job id.
    pub fn no_job(id: &str) -> Self {
        Self::new(StatusCode::NOT_FOUND, "not_found", format!("no job {id:?}"))
    }

    /// 500 from anything.
    pub fn internal(e: impl std::fmt::Display) -> Self {
        tracing::error!("internal error: {e}");
        Self::new(StatusCode::INTERNAL_SERVER_ERROR, "internal", e.to_string())
    }
}

impl IntoResponse for Error {
    fn into_response(self) -> Response {
        (self.status, Json(self.body)).into_response()
    }
}

/// A JSON body that failed to parse as an error answer: syntax errors are 400, well-formed
/// JSON of the wrong shape is 422 naming the field serde reports.
pub fn from_json_error(e: &serde_json::Error) -> Error {
    use serde_json::error::Category;
    let msg = e.to_string();
    match e.classify() {
        Category::Syntax | Category::Eof | Category::Io => {
            Error::new(StatusCode::BAD_REQUEST, "malformed_json", msg)
        }
        Category::Data => {
            let field = if let Some(rest) = msg.split("unknown field `").nth(1) {
                rest.split('`').next().unwrap_or("").to_string()
            } else if msg.contains("unknown variant") {
                "kind".to_string()
            } else if let Some(rest) = msg.split("missing field `").nth(1) {
                rest.split('`').next().unwrap_or("").to_string()
            } else {
                String::new()
            };
            Error {
                status: StatusCode::UNPROCESSABLE_ENTITY,
                body: ApiError {
                    error: "invalid_field".into(),
                    field: (!field.is_empty()).then_some(field),
                    message: msg,
                },
            }
        }
    }
}
