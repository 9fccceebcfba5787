//! PVN2's map projection against the renderer: a map cell's centre, projected by the plan the
//! feature sampling uses, lands on the pixels the renderer draws a marker on the ground at that
//! cell (within a pixel), from the drone's own body-mounted camera.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use aviary_learners::ground_map::grid::MapGrid;
use aviary_learners::ground_map::projection::ProjectionPlan;
use aviary_proto::WorldKind;
use aviary_sim::math::{DQuat, DVec2, DVec3};
use aviary_sim::render::{Camera, Intrinsics, Lighting, Mount, Renderer, Scene};
use aviary_sim::rng::stream;
use aviary_sim::world::{ObjectClass, Primitive, World};

#[test]
fn map_cells_project_onto_the_pixels_the_renderer_draws_them_at() {
    let mut renderer =
        Renderer::new().expect("a graphics adapter (./test installs mesa-vulkan-drivers)");
    let grid = MapGrid::global(DVec2::ZERO, 4.7, 32);
    let yaw: f64 = 0.2;
    let cam = Camera::on_body(
        Intrinsics::default(),
        &Mount::default(),
        DVec3::new(0.4, 2.0, 0.7),
        DQuat::from_rotation_z(yaw),
    );
    let plan = ProjectionPlan::new(&grid, &cam, (32, 24), 4.0);
    let mut checked = 0;
    for (row, col) in [(16, 14), (18, 19), (15, 22), (20, 12)] {
        let c = grid.cell_centre(row, col);
        let mut w = World::new(
            WorldKind::ArenaCage,
            DVec2::splat(-1.0),
            DVec2::splat(6.0),
            3.0,
        );
        // A flat 20 cm tile lying on the ground, centred on the cell.
        let id = w.add_object(
            ObjectClass::Landmark,
            "tile",
            true,
            DVec3::new(c.x, c.y, 0.0),
            vec![(
                Primitive::Cuboid {
                    half_extents: [0.1, 0.1, 0.002],
                },
                DVec3::new(c.x, c.y, 0.002),
                0.0,
                [0.9, 0.1, 0.1],
            )],
        );
        w.finish();
        let scene = Scene::with_lighting(&w, Lighting::default(), 0.0, &mut stream(0, 9));
        let frame = renderer.render_one(&scene, cam).unwrap();
        let uv = plan.uv[row * grid.cells + col].expect("the cell is in front of the camera");
        let (cx, cy) = frame.centroid_of(id).expect("the tile is in view");
        assert!(
            (cx - uv.x).abs() < 1.0 && (cy - uv.y).abs() < 1.0,
            "cell ({row}, {col}): rendered at ({cx:.2}, {cy:.2}), projected at {uv:?}"
        );
        assert!(plan.coverage()[row * grid.cells + col] > 0.99);
        checked += 1;
    }
    assert_eq!(checked, 4);
}
