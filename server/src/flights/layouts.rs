//! `GET /v1/layouts`: a generated arena layout as a client shows it before a flight: its
//! landmarks (names, the phrases that refer to them, positions), its generated instruction
//! and a rendered top-down map.

use std::io::Cursor;

use aviary_learners::pvn::live_flight::generated_layout;
use aviary_proto::flights::{Layout, LayoutLandmark, StartPose};
use aviary_proto::world::WorldKind;
use aviary_sim::render::{Camera, Randomisation, Scene};

use super::Flights;

/// Width of the top-down map, pixels.
pub const MAP_WIDTH: u32 = 384;

/// Why a layout could not be shown.
#[derive(Debug, thiserror::Error)]
pub enum LayoutError {
    /// The world or seed is not one that has a layout.
    #[error(transparent)]
    Learn(#[from] aviary_learners::LearnError),
    /// Rendering the map failed.
    #[error(transparent)]
    Render(#[from] aviary_sim::render::RenderError),
}

/// The layout `seed` of `world`, its map rendered with one of `flights`' renderers.
pub fn layout(flights: &Flights, world: WorldKind, seed: u64) -> Result<Layout, LayoutError> {
    let (arena, generated) = generated_layout(world, seed)?;
    let w = &arena.world;
    // The map shows the layout as it is, without the per-episode colour randomisation.
    let scene = Scene::new(w, seed, &Randomisation::none());
    let camera = Camera::top_down(MAP_WIDTH, w.bounds_min, w.bounds_max, 60.0);
    let mut renderer = flights.take_renderer()?;
    let frame = renderer.render_one(&scene, camera);
    flights.give_back_renderer(renderer);
    let image = frame?.rgb_image();
    let mut png = Vec::new();
    // Writing a PNG into memory only fails on an empty image, which a map never is.
    let _ = image.write_to(&mut Cursor::new(&mut png), image::ImageFormat::Png);
    let start = generated.path.first().copied().unwrap_or_default();
    Ok(Layout {
        world,
        seed,
        min: w.bounds_min.to_array(),
        max: w.bounds_max.to_array(),
        landmarks: arena
            .landmarks
            .iter()
            .map(|l| LayoutLandmark {
                name: l.def.name.to_string(),
                phrases: l.def.phrases.iter().map(|p| p.to_string()).collect(),
                position: l.position.to_array(),
                radius_m: l.radius,
            })
            .collect(),
        generated_instruction: generated.text.clone(),
        generated_path: generated.path.clone(),
        start: StartPose {
            x: start[0],
            y: start[1],
            yaw: generated.start_yaw.unwrap_or(0.0),
        },
        top_down_png: {
            use base64::Engine;
            base64::engine::general_purpose::STANDARD.encode(png)
        },
    })
}
