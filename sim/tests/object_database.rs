//! The object database's rendered crops: they show the object, they are the same for the
//! same seed, and the built-in database is complete and reproducible.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use aviary_proto::WorldKind;
use aviary_proto::world::{ArenaConfig, LandmarkSet};
use aviary_sim::object_database::builtin::{builtin_database, landmark_entry};
use aviary_sim::object_database::crops::render_crops;
use aviary_sim::object_database::{CROP_SIZE, MIN_IMAGES};
use aviary_sim::render::Renderer;
use aviary_sim::rng::stream;
use aviary_sim::world::arena::Arena;
use aviary_sim::world::landmarks::find;
use aviary_sim::world::novel_objects::{is_held_out, novel_objects};

/// Mean colour of a crop's centre (where the object is).
fn centre_mean(img: &image::RgbImage) -> [f64; 3] {
    let mut s = [0.0; 3];
    let mut n = 0.0;
    for y in 12..20 {
        for x in 12..20 {
            let p = img.get_pixel(x, y).0;
            for c in 0..3 {
                s[c] += f64::from(p[c]);
            }
            n += 1.0;
        }
    }
    s.map(|v| v / n)
}

#[test]
fn crops_of_a_held_out_object_show_it_and_repeat_by_seed() {
    let mut r = Renderer::new().unwrap();
    let def = novel_objects()
        .iter()
        .find(|d| is_held_out(d.name))
        .unwrap();
    let a = render_crops(&mut r, def, 1.0, MIN_IMAGES, 5).unwrap();
    let b = render_crops(&mut r, def, 1.0, MIN_IMAGES, 5).unwrap();
    assert_eq!(a.len(), MIN_IMAGES);
    assert_eq!(a, b, "same seed, same crops");
    let c = render_crops(&mut r, def, 1.0, MIN_IMAGES, 6).unwrap();
    assert_ne!(a, c, "another seed, other views");
    for img in &a {
        assert_eq!(img.dimensions(), (CROP_SIZE, CROP_SIZE));
        // Not a flat image: the object and some ground.
        let px: Vec<[u8; 3]> = img.pixels().map(|p| p.0).collect();
        let distinct: std::collections::BTreeSet<[u8; 3]> = px.iter().copied().collect();
        assert!(distinct.len() > 20, "{} colours", distinct.len());
    }
    // The crops of two differently coloured objects differ where the object is.
    let other = novel_objects()
        .iter()
        .find(|d| d.name != def.name && !is_held_out(d.name))
        .unwrap();
    let o = render_crops(&mut r, other, 1.0, MIN_IMAGES, 5).unwrap();
    let d: f64 = (0..3)
        .map(|k| (centre_mean(&a[0])[k] - centre_mean(&o[0])[k]).abs())
        .sum();
    assert!(d > 10.0, "centre colours differ by {d}");
}

#[test]
fn the_builtin_database_is_complete_and_reproducible() {
    let mut r = Renderer::new().unwrap();
    let db = builtin_database(&mut r).unwrap();
    assert_eq!(db.len(), 63 + novel_objects().len() - 12);
    assert!(db.entries().iter().all(|e| e.builtin()));
    assert!(db.get("planter").is_some());
    let held = novel_objects()
        .iter()
        .find(|d| is_held_out(d.name))
        .unwrap();
    assert!(
        db.get(held.name).is_none(),
        "held-out objects are not built in"
    );
    // One entry rendered again equals the database's.
    let again = landmark_entry(&mut r, find("planter").unwrap(), true).unwrap();
    assert_eq!(Some(&again), db.get("planter"));
}

#[test]
fn unseen_arenas_hold_only_held_out_objects() {
    let config = ArenaConfig {
        landmark_set: LandmarkSet::Unseen,
        ..ArenaConfig::cage()
    };
    for seed in 0..10 {
        let a = Arena::generate(WorldKind::ArenaCage, &config, &mut stream(seed, 1), seed).unwrap();
        assert!(a.landmarks.len() >= config.landmarks_min);
        assert!(a.landmarks.iter().all(|l| is_held_out(l.def.name)));
        let back = Arena::from_placements(WorldKind::ArenaCage, &config, &a.placements()).unwrap();
        assert_eq!(back.placements(), a.placements());
    }
    let seen = ArenaConfig {
        landmark_set: LandmarkSet::Seen,
        ..ArenaConfig::cage()
    };
    let mut novel = 0;
    for seed in 0..10 {
        let a = Arena::generate(WorldKind::ArenaCage, &seen, &mut stream(seed, 1), seed).unwrap();
        assert!(a.landmarks.iter().all(|l| !is_held_out(l.def.name)));
        novel += a
            .landmarks
            .iter()
            .filter(|l| novel_objects().iter().any(|d| d.name == l.def.name))
            .count();
    }
    assert!(novel > 0, "seen arenas draw novel training objects too");
}
