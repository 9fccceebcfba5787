//! Object database routes (few-shot grounding): list, add (multipart upload), get, delete,
//! and the crops' images.

use aviary_proto::FieldError;
use aviary_proto::jobs::ApiError;
use aviary_proto::objects::ObjectInfo;
use aviary_sim::object_database::{
    MAX_IMAGES, MAX_PHRASES, MIN_IMAGES, MIN_PHRASES, ObjectEntry, decode_image, normalise_phrase,
    validate_name,
};
use axum::Json;
use axum::body::Body;
use axum::extract::multipart::{Multipart, MultipartRejection};
use axum::extract::{Request, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use tower::ServiceExt;
use tower_http::services::ServeFile;
use utoipa::{IntoParams, ToSchema};

use super::AppState;
use super::error::Error;
use super::extract::ApiPath;
use crate::storage::ObjectError;

type Answer<T> = Result<T, Error>;

/// Largest `POST /v1/objects` body, bytes (64 photos of ~0.5 MB; other routes keep the
/// server's `--body-limit`).
pub const UPLOAD_LIMIT: usize = 32 << 20;

fn object_error(e: ObjectError) -> Error {
    match e {
        ObjectError::Exists(name) => Error {
            status: StatusCode::CONFLICT,
            body: ApiError {
                error: "exists".into(),
                field: Some("name".into()),
                message: format!("an object called {name:?} already exists"),
            },
        },
        ObjectError::NotFound(name) => Error::new(
            StatusCode::NOT_FOUND,
            "not_found",
            format!("no object {name:?}"),
        ),
        ObjectError::Builtin(name) => Error {
            status: StatusCode::CONFLICT,
            body: ApiError {
                error: "builtin".into(),
                field: Some("name".into()),
                message: format!("{name:?} is built in and cannot be deleted"),
            },
        },
        other => Error::internal(other),
    }
}

/// Runs blocking store work (file writes, rendering) off the async runtime.
async fn blocking<T: Send + 'static>(
    f: impl FnOnce() -> Result<T, ObjectError> + Send + 'static,
) -> Answer<T> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(Error::internal)?
        .map_err(object_error)
}

/// `GET /v1/objects`: every object of the database, built-in ones first.
#[utoipa::path(get, path = "/objects", tag = "objects",
    responses(
        (status = 200, description = "The objects", body = Vec<ObjectInfo>),
        (status = 401, description = "Missing or wrong bearer token", body = ApiError),
    ),
    security(("bearer" = [])))]
pub async fn list(State(app): State<AppState>) -> Answer<Json<Vec<ObjectInfo>>> {
    let hub = app.hub.clone();
    Ok(Json(blocking(move || hub.objects.list(&hub.store)).await?))
}

/// The form of `POST /v1/objects` (`multipart/form-data`).
#[derive(Debug, ToSchema)]
#[allow(dead_code)]
pub struct ObjectUpload {
    /// Name: 1-48 lower-case letters, digits and single hyphens, starting with a letter.
    name: String,
    /// Referring phrases, 5-64 fields (`the red pagoda`), each 1-80 bytes.
    phrase: Vec<String>,
    /// Images of the object, 5-64 PNG or JPEG files (any size up to 4096 px a side; each is
    /// resized to a 32 x 32 crop and should show the object filling it).
    #[schema(value_type = Vec<String>, format = Binary)]
    image: Vec<Vec<u8>>,
}

fn field_error(field: impl Into<String>, problem: impl Into<String>) -> Error {
    Error::field(FieldError::new(field, problem))
}

fn multipart_error(e: axum::extract::multipart::MultipartError) -> Error {
    let status = e.status();
    Error::new(
        status,
        if status == StatusCode::PAYLOAD_TOO_LARGE {
            "body_too_large"
        } else {
            "bad_multipart"
        },
        e.body_text(),
    )
}

/// `POST /v1/objects`: adds an object from a `multipart/form-data` form with a `name`
/// field, repeated `phrase` fields and repeated `image` files. Every part is checked before
/// anything is stored; a refused upload stores nothing.
#[utoipa::path(post, path = "/objects", tag = "objects",
    request_body(content = ObjectUpload, content_type = "multipart/form-data"),
    responses(
        (status = 201, description = "Added", body = ObjectInfo),
        (status = 400, description = "Not a well-formed multipart/form-data body", body = ApiError),
        (status = 401, description = "Missing or wrong bearer token", body = ApiError),
        (status = 409, description = "An object with this `name` exists (field `name`)", body = ApiError),
        (status = 413, description = "Body over 32 MiB", body = ApiError),
        (status = 415, description = "Not multipart/form-data", body = ApiError),
        (status = 422, description = "A field is missing, repeated, unknown or invalid (named in `field`: `name`, `phrase`, `phrase[i]`, `image`, `image[i]`)", body = ApiError),
    ),
    security(("bearer" = [])))]
pub async fn add(
    State(app): State<AppState>,
    form: Result<Multipart, MultipartRejection>,
) -> Answer<Response> {
    let mut form = form.map_err(|e| {
        let status = if e.status() == StatusCode::BAD_REQUEST {
            // axum answers 400 for a missing or non-multipart content type.
            StatusCode::UNSUPPORTED_MEDIA_TYPE
        } else {
            e.status()
        };
        Error::new(status, "bad_content_type", e.body_text())
    })?;
    let mut name: Option<String> = None;
    let mut phrases: Vec<String> = Vec::new();
    let mut images: Vec<axum::body::Bytes> = Vec::new();
    while let Some(part) = form.next_field().await.map_err(multipart_error)? {
        let field = part.name().unwrap_or("").to_string();
        match field.as_str() {
            "name" => {
                if name.is_some() {
                    return Err(field_error("name", "is given twice"));
                }
                name = Some(part.text().await.map_err(multipart_error)?);
            }
            "phrase" => {
                if phrases.len() == MAX_PHRASES {
                    return Err(field_error(
                        "phrase",
                        format!("at most {MAX_PHRASES} phrases"),
                    ));
                }
                phrases.push(part.text().await.map_err(multipart_error)?);
            }
            "image" => {
                if images.len() == MAX_IMAGES {
                    return Err(field_error("image", format!("at most {MAX_IMAGES} images")));
                }
                images.push(part.bytes().await.map_err(multipart_error)?);
            }
            other => {
                return Err(field_error(
                    other,
                    "unknown field: the form has name, phrase and image",
                ));
            }
        }
    }
    let name = name.ok_or_else(|| field_error("name", "is required"))?;
    validate_name(&name).map_err(Error::field)?;
    if phrases.len() < MIN_PHRASES {
        return Err(field_error(
            "phrase",
            format!(
                "need {MIN_PHRASES}-{MAX_PHRASES} phrases, got {}",
                phrases.len()
            ),
        ));
    }
    for (i, p) in phrases.iter().enumerate() {
        normalise_phrase(i, p).map_err(Error::field)?;
    }
    if images.len() < MIN_IMAGES {
        return Err(field_error(
            "image",
            format!(
                "need {MIN_IMAGES}-{MAX_IMAGES} images, got {}",
                images.len()
            ),
        ));
    }
    let hub = app.hub.clone();
    let stored = tokio::task::spawn_blocking(move || {
        let mut decoded = Vec::with_capacity(images.len());
        for (i, bytes) in images.iter().enumerate() {
            decoded.push(decode_image(i, bytes).map_err(Error::field)?);
        }
        let entry = ObjectEntry::new(&name, &phrases, decoded, false).map_err(Error::field)?;
        hub.objects.add(&hub.store, &entry).map_err(object_error)
    })
    .await
    .map_err(Error::internal)??;
    let location = format!("/v1/objects/{}", stored.name);
    Ok((
        StatusCode::CREATED,
        [(header::LOCATION, location)],
        Json(stored),
    )
        .into_response())
}

/// The `{name}` of an object route.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Path)]
pub struct ObjectPath {
    /// Object name.
    pub name: String,
}

/// `GET /v1/objects/{name}`.
#[utoipa::path(get, path = "/objects/{name}", tag = "objects", params(ObjectPath),
    responses(
        (status = 200, description = "The object", body = ObjectInfo),
        (status = 401, description = "Missing or wrong bearer token", body = ApiError),
        (status = 404, description = "No such object", body = ApiError),
    ),
    security(("bearer" = [])))]
pub async fn get_object(
    State(app): State<AppState>,
    ApiPath(ObjectPath { name }): ApiPath<ObjectPath>,
) -> Answer<Json<ObjectInfo>> {
    let hub = app.hub.clone();
    let n = name.clone();
    blocking(move || hub.objects.get(&hub.store, &n))
        .await?
        .map(Json)
        .ok_or_else(|| object_error(ObjectError::NotFound(name)))
}

/// `DELETE /v1/objects/{name}`: user objects only (built-in ones answer 409).
#[utoipa::path(delete, path = "/objects/{name}", tag = "objects", params(ObjectPath),
    responses(
        (status = 204, description = "Deleted with its crops"),
        (status = 401, description = "Missing or wrong bearer token", body = ApiError),
        (status = 404, description = "No such object", body = ApiError),
        (status = 409, description = "The object is built in", body = ApiError),
    ),
    security(("bearer" = [])))]
pub async fn delete_object(
    State(app): State<AppState>,
    ApiPath(ObjectPath { name }): ApiPath<ObjectPath>,
) -> Answer<StatusCode> {
    let hub = app.hub.clone();
    blocking(move || hub.objects.delete(&hub.store, &name)).await?;
    Ok(StatusCode::NO_CONTENT)
}

/// The `{name}` and `{i}` of an object image route.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Path)]
pub struct ObjectImagePath {
    /// Object name.
    pub name: String,
    /// Crop index, from 0.
    pub i: usize,
}

/// `GET /v1/objects/{name}/images/{i}`: crop `i` (32 x 32 PNG). A built-in object's crops
/// are rendered on their first request.
#[utoipa::path(get, path = "/objects/{name}/images/{i}", tag = "objects", params(ObjectImagePath),
    responses(
        (status = 200, description = "The crop", content((Vec<u8> = "image/png"))),
        (status = 400, description = "`i` is not a number", body = ApiError),
        (status = 401, description = "Missing or wrong bearer token", body = ApiError),
        (status = 404, description = "No such object or crop", body = ApiError),
    ),
    security(("bearer" = [])))]
pub async fn image(
    State(app): State<AppState>,
    ApiPath(ObjectImagePath { name, i }): ApiPath<ObjectImagePath>,
    req: Request,
) -> Answer<Response> {
    let hub = app.hub.clone();
    let n = name.clone();
    let path = blocking(move || hub.objects.image_path(&hub.store, &n, i))
        .await?
        .ok_or_else(|| {
            Error::new(
                StatusCode::NOT_FOUND,
                "not_found",
                format!("object {name:?} has no image {i}"),
            )
        })?;
    let r = ServeFile::new(path)
        .oneshot(req)
        .await
        .map_err(Error::internal)?;
    Ok(r.map(Body::new))
}
