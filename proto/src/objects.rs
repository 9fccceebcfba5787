//! The few-shot object database as the HTTP API shows it (`/v1/objects`).

use serde::{Deserialize, Serialize};

/// One object of the database: its name, its referring phrases and its image crops.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ObjectInfo {
    /// Name: lower-case letters, digits and single hyphens (`red-pagoda`).
    pub name: String,
    /// Referring phrases, normalised (lower-case, single spaces): `the red pagoda`.
    pub phrases: Vec<String>,
    /// URLs of its crops (32 x 32 PNG), relative to the server:
    /// `/v1/objects/{name}/images/{i}`.
    pub images: Vec<String>,
    /// Rendered from the landmarks aviary ships (cannot be deleted), not added by a user.
    pub builtin: bool,
}
