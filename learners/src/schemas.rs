//! OpenAPI schema pieces that several task configurations share (their `world` fields).

/// `world`'s schema: the arena families only.
pub fn arena_world_schema() -> utoipa::openapi::schema::Object {
    use utoipa::openapi::schema::{ObjectBuilder, Type};
    ObjectBuilder::new()
        .schema_type(Type::String)
        .enum_values(Some(["arena-cage", "arena-large"]))
        .default(Some(serde_json::json!("arena-cage")))
        .description(Some("An arena family: `arena-cage` or `arena-large`."))
        .build()
}
