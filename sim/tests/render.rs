//! Rendering checked against geometry: areas, colours, depths and positions of known objects.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use aviary_proto::{EpisodeSpec, OrchardScenario, PolicySpec, WorldKind, WorldSpec};
use aviary_sim::episode::Episode;
use aviary_sim::math::{DVec2, DVec3};
use aviary_sim::render::{
    Camera, Intrinsics, Lighting, Mount, Randomisation, Renderer, Scene, ViewRequest,
};
use aviary_sim::rng::stream;
use aviary_sim::world::{ObjectClass, Primitive, World};

fn renderer() -> Renderer {
    Renderer::new().expect("a graphics adapter (install mesa-vulkan-drivers on CPU-only machines)")
}

fn ground_world() -> World {
    World::new(
        WorldKind::Orchard,
        DVec2::splat(-10.0),
        DVec2::splat(10.0),
        5.0,
    )
}

fn scene(w: &World, lighting: Lighting) -> Scene {
    Scene::with_lighting(w, lighting, 0.0, &mut stream(0, 9))
}

#[test]
fn a_fruit_on_the_optical_axis_fills_the_projected_disc_at_the_centre() {
    let mut r = renderer();
    let mut w = ground_world();
    let (d, radius) = (0.25, 0.04);
    let fruit = DVec3::new(d, 0.0, 1.5);
    let id = w.add_object(
        ObjectClass::Fruit,
        "fruit",
        false,
        fruit,
        vec![(Primitive::Sphere { radius }, fruit, 0.0, [1.0, 0.5, 0.0])],
    );
    w.finish();
    let cam = Camera::looking(Intrinsics::default(), DVec3::new(0.0, 0.0, 1.5), 0.0, 0.0);
    let f = r.render_one(&scene(&w, Lighting::default()), cam).unwrap();
    for (x, y) in [(63, 47), (64, 47), (63, 48), (64, 48)] {
        assert_eq!(f.ids[f.index(x, y)], id, "centre pixel ({x}, {y})");
    }
    let alpha = (radius / d).asin();
    let expected = std::f64::consts::PI * (Intrinsics::default().focal() * alpha.tan()).powi(2);
    let area = f.pixels_of(id) as f64;
    assert!(
        (area - expected).abs() / expected < 0.1,
        "area {area} px vs disc {expected:.1} px"
    );
    let (cx, cy) = f.centroid_of(id).unwrap();
    assert!(
        (cx - 64.0).abs() < 0.5 && (cy - 48.0).abs() < 0.5,
        "centroid {cx}, {cy}"
    );
}

#[test]
fn projection_agrees_with_the_rendered_centroid_within_a_pixel() {
    let mut r = renderer();
    let cam = Camera::looking(Intrinsics::default(), DVec3::new(0.0, 0.0, 1.5), 0.3, 0.1);
    for target in [
        DVec3::new(1.0, 0.6, 1.7),
        DVec3::new(1.5, 0.1, 1.0),
        DVec3::new(0.8, 0.5, 1.3),
    ] {
        let mut w = ground_world();
        let id = w.add_object(
            ObjectClass::Fruit,
            "fruit",
            false,
            target,
            vec![(
                Primitive::Sphere { radius: 0.05 },
                target,
                0.0,
                [1.0, 0.5, 0.0],
            )],
        );
        w.finish();
        let f = r.render_one(&scene(&w, Lighting::default()), cam).unwrap();
        let (uv, _) = cam.project(target).unwrap();
        let (cx, cy) = f.centroid_of(id).expect("fruit visible");
        assert!(
            (cx - uv.x).abs() < 1.0 && (cy - uv.y).abs() < 1.0,
            "centroid ({cx:.2}, {cy:.2}) vs projection {uv:?}"
        );
    }
}

#[test]
fn landmark_pixels_show_the_landmark_colour() {
    let mut r = renderer();
    let mut w = ground_world();
    let colour = [0.1f32, 0.25, 0.85];
    let centre = DVec3::new(2.0, 0.2, 0.4);
    let id = w.add_object(
        ObjectClass::Landmark,
        "blue-box",
        true,
        DVec3::new(2.0, 0.2, 0.0),
        vec![(
            Primitive::Cuboid {
                half_extents: [0.3, 0.3, 0.4],
            },
            centre,
            0.4,
            colour,
        )],
    );
    w.finish();
    let cam = Camera::looking(Intrinsics::default(), DVec3::new(0.0, 0.0, 0.7), 0.1, 0.15);
    // Unlit: the exact albedo.
    let f = r.render_one(&scene(&w, Lighting::flat()), cam).unwrap();
    let want = colour.map(|c| (c * 255.0).round() as i32);
    let n = f.pixels_of(id);
    assert!(n > 200, "landmark covers {n} px");
    for (i, _) in f.ids.iter().enumerate().filter(|(_, v)| **v == id) {
        let px = [
            f.rgb[3 * i] as i32,
            f.rgb[3 * i + 1] as i32,
            f.rgb[3 * i + 2] as i32,
        ];
        assert!(
            (0..3).all(|c| (px[c] - want[c]).abs() <= 1),
            "pixel {px:?} vs {want:?}"
        );
    }
    // Lit: every pixel is the albedo times one light factor (chromaticity preserved).
    let f = r.render_one(&scene(&w, Lighting::default()), cam).unwrap();
    for (i, _) in f.ids.iter().enumerate().filter(|(_, v)| **v == id) {
        let k = f.rgb[3 * i + 2] as f32 / (colour[2] * 255.0);
        for (c, albedo) in colour.iter().enumerate().take(2) {
            let predicted = albedo * 255.0 * k;
            assert!(
                (f.rgb[3 * i + c] as f32 - predicted).abs() <= 2.5,
                "channel {c}: {} vs {predicted}",
                f.rgb[3 * i + c]
            );
        }
    }
}

#[test]
fn depth_matches_ray_cast_distance_within_two_percent() {
    let mut r = renderer();
    for (spec, seed) in [
        (WorldSpec::orchard(OrchardScenario::HeadOn), 4),
        (WorldSpec::preset(WorldKind::ArenaCage), 6),
    ] {
        let ep = Episode::new(&EpisodeSpec::new(spec, seed, PolicySpec::Expert)).unwrap();
        let world = ep.task().world();
        let s = ep.quadrotor().state();
        let cam = Camera::on_body(
            Intrinsics::default(),
            &Mount {
                tilt_down_rad: 0.25,
                ..Mount::default()
            },
            s.position,
            s.attitude,
        );
        let f = r
            .render_one(&Scene::new(world, seed, &Randomisation::default()), cam)
            .unwrap();
        let (mut checked, mut worst, mut mismatched) = (0, 0.0f64, 0);
        for y in (1..f.height - 1).step_by(3) {
            for x in (1..f.width - 1).step_by(3) {
                let id = f.ids[f.index(x, y)];
                let d0 = f.depth[f.index(x, y)];
                // Away from silhouettes: the same object and a smooth surface all around (an
                // object's overlapping parts, like leaf clusters, share one id).
                let interior = (0..9).all(|k| {
                    let i = f.index(x + k % 3 - 1, y + k / 3 - 1);
                    f.ids[i] == id && (f.depth[i] - d0).abs() < 0.05 * d0
                });
                if id == 0 || !interior {
                    continue;
                }
                let uv = DVec2::new(x as f64 + 0.5, y as f64 + 0.5);
                let dir = cam.pixel_ray(uv);
                let hit = world
                    .cast_ray(cam.position, dir, 500.0, true)
                    .expect("a surface behind a covered pixel");
                if hit.object_id != id {
                    mismatched += 1;
                    continue;
                }
                let expected = hit.distance * dir.dot(cam.forward());
                let err = (f.depth[f.index(x, y)] as f64 - expected).abs() / expected;
                worst = worst.max(err);
                checked += 1;
            }
        }
        assert!(
            checked > 300,
            "only {checked} pixels checked, {mismatched} hit another object"
        );
        assert!(worst < 0.02, "worst relative depth error {worst}");
    }
}

#[test]
fn same_seed_same_bytes_and_batches_match_single_views() {
    let ep = Episode::new(&EpisodeSpec::new(
        WorldSpec::orchard(OrchardScenario::Hidden),
        12,
        PolicySpec::Expert,
    ))
    .unwrap();
    let s = ep.quadrotor().state();
    let cam = Camera::on_body(
        Intrinsics::default(),
        &Mount::default(),
        s.position,
        s.attitude,
    );
    let render = |seed: u64| {
        let scene = Scene::new(ep.task().world(), seed, &Randomisation::default());
        renderer().render_one(&scene, cam).unwrap()
    };
    let (a, b) = (render(12), render(12));
    assert!(a == b, "two renders of one seed differ");
    assert!(a.rgb != render(13).rgb, "another seed randomises the look");
    // The same view inside a batch of eight (at another atlas position) renders identically.
    let scene = Scene::new(ep.task().world(), 12, &Randomisation::default());
    let other = Camera::looking(Intrinsics::default(), DVec3::new(0.0, -3.0, 1.5), 1.5, 0.0);
    let mut views = vec![
        ViewRequest {
            scene: &scene,
            camera: other
        };
        8
    ];
    views[5] = ViewRequest {
        scene: &scene,
        camera: cam,
    };
    let frames = renderer().render(&views).unwrap();
    assert_eq!(frames.len(), 8);
    let differing = (0..a.ids.len())
        .filter(|&i| {
            frames[5].ids[i] != a.ids[i]
                || frames[5].rgb[3 * i..3 * i + 3] != a.rgb[3 * i..3 * i + 3]
        })
        .count();
    assert!(
        differing == 0,
        "{differing} pixels differ between the batched and the single view"
    );
}

#[test]
fn top_down_map_puts_objects_where_the_world_has_them() {
    let mut r = renderer();
    let ep = Episode::new(&EpisodeSpec::new(
        WorldSpec::preset(WorldKind::ArenaCage),
        2,
        PolicySpec::Expert,
    ))
    .unwrap();
    let aviary_sim::episode::Task::Arena(task) = ep.task() else {
        panic!("arena")
    };
    let w = &task.arena.world;
    let cam = Camera::top_down(256, w.bounds_min, w.bounds_max, 10.0);
    let f = r
        .render_one(&Scene::new(w, 2, &Randomisation::none()), cam)
        .unwrap();
    for l in &task.arena.landmarks {
        let top = DVec3::new(l.position.x, l.position.y, l.height);
        let (uv, _) = cam.project(top).unwrap();
        // Within the footprint the map shows this landmark (the top of its tallest part is
        // central for every catalogue object but a few thin ones).
        let (x, y) = (uv.x.floor() as u32, uv.y.floor() as u32);
        let near = (0..25).any(|k| {
            let (xx, yy) = ((x + k % 5).saturating_sub(2), (y + k / 5).saturating_sub(2));
            xx < f.width && yy < f.height && f.ids[f.index(xx, yy)] == l.object_id
        });
        assert!(near, "{} not drawn at {uv:?}", l.def.name);
    }
}
