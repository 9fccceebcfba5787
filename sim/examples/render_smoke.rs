//! Renders one first-person view and a top-down map of a world (a quick look).

use aviary_proto::{EpisodeSpec, OrchardScenario, PolicySpec, WorldKind, WorldSpec};
use aviary_sim::episode::Episode;
use aviary_sim::render::{Camera, Intrinsics, Mount, Randomisation, Renderer, Scene};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut r = Renderer::new()?;
    println!("{:?}", r.device());
    for (name, world) in [
        ("orchard", WorldSpec::orchard(OrchardScenario::HeadOn)),
        ("cage", WorldSpec::preset(WorldKind::ArenaCage)),
    ] {
        let ep = Episode::new(&EpisodeSpec::new(world, 3, PolicySpec::Expert))?;
        let scene = Scene::new(ep.task().world(), 3, &Randomisation::default());
        let s = ep.quadrotor().state();
        let cam = Camera::on_body(
            Intrinsics {
                width: 256,
                height: 192,
                ..Intrinsics::default()
            },
            &Mount::default(),
            s.position,
            s.attitude,
        );
        let f = r.render_one(&scene, cam)?;
        f.save_rgb(std::path::Path::new(&format!("/tmp/{name}_rgb.png")))?;
        f.class_image(&scene)
            .save(format!("/tmp/{name}_mask.png"))?;
        let w = ep.task().world();
        let top = Camera::top_down(256, w.bounds_min, w.bounds_max, 30.0);
        let t = r.render_one(&scene, top)?;
        t.save_rgb(std::path::Path::new(&format!("/tmp/{name}_top.png")))?;
    }
    Ok(())
}
