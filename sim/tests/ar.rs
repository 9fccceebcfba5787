//! Augmented-reality datasets: every mask matches the object composited into its image.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use aviary_proto::WorldKind;
use aviary_sim::render::Renderer;
use aviary_sim::render::ar::{ArConfig, ArIndex, compose, write_dataset};

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("aviary-ar-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn jitter(c: u8, b: f32, k: f32) -> u8 {
    ((c as f32 - 128.0) * k + 128.0 + b)
        .round()
        .clamp(0.0, 255.0) as u8
}

fn check(dir: &std::path::Path, world: WorldKind) {
    let mut r = Renderer::new().unwrap();
    let index: ArIndex =
        serde_json::from_str(&std::fs::read_to_string(dir.join("index.json")).unwrap()).unwrap();
    let mut with_objects = 0;
    for rec in &index.samples {
        let image = image::open(dir.join(&rec.image)).unwrap().to_rgb8();
        let mask = image::open(dir.join(&rec.mask)).unwrap().to_luma8();
        let background = image::open(dir.join(&rec.background_image))
            .unwrap()
            .to_rgb8();
        // Outside the mask, the image is exactly the jittered background.
        for (x, y, m) in mask.enumerate_pixels() {
            if m.0[0] == 0 {
                let want = background
                    .get_pixel(x, y)
                    .0
                    .map(|c| jitter(c, rec.brightness, rec.contrast));
                assert_eq!(
                    image.get_pixel(x, y).0,
                    want,
                    "background pixel ({x}, {y}) of {}",
                    rec.image
                );
            }
        }
        // Re-compositing from the record alone reproduces image and mask byte for byte.
        let (again, again_mask, _) = compose(&mut r, rec, world).unwrap();
        assert!(again == image, "{} does not re-composite", rec.image);
        assert!(
            again_mask == mask,
            "{} mask does not re-composite",
            rec.mask
        );
        // Boxes and pixel counts describe the mask.
        for o in &rec.objects {
            let n = mask.pixels().filter(|p| p.0[0] == o.index).count() as u32;
            assert_eq!(n, o.pixels, "{}", o.name);
            if n > 0 {
                let inside = mask
                    .enumerate_pixels()
                    .filter(|(x, y, p)| {
                        p.0[0] == o.index
                            && *x >= o.bbox[0]
                            && *x < o.bbox[2]
                            && *y >= o.bbox[1]
                            && *y < o.bbox[3]
                    })
                    .count() as u32;
                assert_eq!(inside, n);
            }
        }
        with_objects += usize::from(rec.objects.iter().any(|o| o.pixels > 0));
    }
    assert!(
        with_objects * 10 >= index.samples.len() * 8,
        "{with_objects}/{} samples show an object",
        index.samples.len()
    );
}

#[test]
fn rendered_background_dataset_re_composites_exactly() {
    let dir = tmp("rendered");
    let mut r = Renderer::new().unwrap();
    let index = write_dataset(&mut r, &ArConfig::default(), &dir, 8, 100).unwrap();
    assert_eq!(index.samples.len(), 8);
    check(&dir, WorldKind::ArenaCage);
}

#[test]
fn user_photo_backgrounds_are_used_and_resized() {
    let dir = tmp("photos");
    // A 64x48 "photo" with a gradient, scaled up to 128x96.
    let photo = dir.join("photo.jpg");
    image::RgbImage::from_fn(64, 48, |x, y| {
        image::Rgb([(x * 4) as u8, (y * 5) as u8, 90])
    })
    .save(&photo)
    .unwrap();
    let config = ArConfig {
        backgrounds: vec![photo],
        ..ArConfig::default()
    };
    let mut r = Renderer::new().unwrap();
    let out = dir.join("set");
    write_dataset(&mut r, &config, &out, 4, 7).unwrap();
    check(&out, WorldKind::ArenaCage);
}
