//! The built-in database: every catalogue landmark and every novel object of the training
//! split, with crops rendered by aviary. The held-out novel objects are left out on
//! purpose: a user adds them (their crops from `aviary objects render`, or photos) to test
//! grounding of objects no model has seen.

use crate::render::{RenderError, Renderer};
use crate::world::landmarks::{CATALOGUE, LandmarkDef};
use crate::world::novel_objects::{is_held_out, novel_objects};

use super::crops::render_crops;
use super::{MIN_IMAGES, ObjectDatabase, ObjectEntry};

/// Phrases the database knows for catalogue objects beyond those the instruction generator
/// uses (which has 3-5 per object; the database wants at least five, as drif's does).
const EXTRA_PHRASES: &[(&str, &[&str])] = &[
    ("planter", &["the green plant"]),
    ("globe", &["the earth globe"]),
    ("gorilla", &["the monkey statue"]),
    ("mushroom", &["the fungus", "the spotted mushroom"]),
    ("palm-tree", &["the palm plant"]),
    ("rock", &["the big rock"]),
    ("banana", &["the banana fruit", "the curved fruit"]),
    ("traffic-cone", &["the safety cone"]),
    ("phone-booth", &["the telephone booth"]),
    ("apple", &["the apple fruit", "the shiny apple"]),
    ("stop-sign", &["the traffic sign"]),
    ("blue-box", &["the blue block"]),
    ("watermelon", &["the melon slice"]),
    ("red-brick", &["the toy brick"]),
    ("pink-flowers", &["the flower patch"]),
    ("barrel", &["the metal barrel"]),
    ("bench", &["the garden bench", "the seat bench"]),
    ("bush", &["the small bush"]),
    ("cactus", &["the cactus plant", "the spiky plant"]),
    ("car", &["the small car"]),
    ("boat", &["the little boat"]),
    ("dumpster", &["the waste container"]),
    ("fire-hydrant", &["the water hydrant", "the fire plug"]),
    ("mailbox", &["the postbox"]),
    ("pine-tree", &["the evergreen"]),
    ("oak-tree", &["the broad tree"]),
    ("pillar", &["the stone column"]),
    ("pyramid", &["the gold pyramid", "the pointed block"]),
    ("snowman", &["the snow figure", "the frosty man"]),
    ("teddy-bear", &["the toy bear"]),
    ("chair", &["the yellow seat", "the dining chair"]),
    ("table", &["the garden table", "the desk"]),
    ("tent", &["the orange shelter", "the camp tent"]),
    ("tyre", &["the rubber tyre"]),
    ("anvil", &["the blacksmith anvil", "the heavy anvil"]),
    ("bucket", &["the purple pail", "the plastic bucket"]),
    ("ladder", &["the tall ladder", "the steps"]),
    ("pumpkin", &["the squash", "the halloween pumpkin"]),
    ("bell", &["the church bell", "the brass bell"]),
    ("fountain", &["the stone fountain", "the water feature"]),
    ("hay-bale", &["the straw", "the round bale"]),
    ("log-pile", &["the stack of logs"]),
    ("rubber-duck", &["the bath duck"]),
    ("lighthouse", &["the beacon tower", "the coastal light"]),
    ("traffic-light", &["the signal light", "the traffic lamp"]),
    ("stool", &["the red seat", "the round stool"]),
    ("mug", &["the big mug"]),
    ("orange", &["the orange fruit", "the round fruit"]),
    ("lamp-post", &["the lamp pole"]),
    ("well", &["the old well", "the water well"]),
    ("windmill", &["the wind turbine", "the mill tower"]),
    ("house", &["the small house"]),
    ("tower", &["the grey tower", "the castle turret"]),
    ("statue", &["the figure"]),
    ("crate", &["the shipping crate"]),
    ("trash-can", &["the rubbish bin"]),
    ("umbrella", &["the sunshade", "the teal umbrella"]),
    ("piano", &["the keyboard", "the upright piano"]),
    ("road-barrier", &["the orange barrier"]),
    ("tombstone", &["the grave marker", "the memorial stone"]),
    ("igloo", &["the snow house", "the dome house"]),
    ("gift-box", &["the wrapped box"]),
    ("beach-ball", &["the pink ball", "the inflatable ball"]),
];

/// Crops rendered per built-in object.
pub const BUILTIN_IMAGES: usize = MIN_IMAGES;

/// Seed of the built-in crops' viewpoints and lighting.
pub const BUILTIN_SEED: u64 = 32;

/// The phrases of a landmark for the database: its own and the extra ones.
pub fn database_phrases(def: &LandmarkDef) -> Vec<String> {
    let extra = EXTRA_PHRASES
        .iter()
        .find(|(n, _)| *n == def.name)
        .map_or(&[][..], |(_, p)| *p);
    def.phrases
        .iter()
        .chain(extra.iter())
        .map(|p| p.to_string())
        .collect()
}

/// The landmarks of the built-in database: the catalogue and the training split's novel
/// objects.
pub fn builtin_landmarks() -> Vec<&'static LandmarkDef> {
    CATALOGUE
        .iter()
        .chain(novel_objects().iter().filter(|d| !is_held_out(d.name)))
        .collect()
}

/// The entry of landmark `def`: its database phrases and [`BUILTIN_IMAGES`] rendered crops
/// (the same for every call: the viewpoints come from [`BUILTIN_SEED`] and the name).
pub fn landmark_entry(
    renderer: &mut Renderer,
    def: &LandmarkDef,
    builtin: bool,
) -> Result<ObjectEntry, RenderError> {
    let seed = BUILTIN_SEED ^ name_seed(def.name);
    let images = render_crops(renderer, def, 1.0, BUILTIN_IMAGES, seed)?;
    ObjectEntry::new(def.name, &database_phrases(def), images, builtin)
        .map_err(|e| RenderError::Image(format!("{}: {e}", def.name)))
}

/// The built-in database (every entry `builtin`).
pub fn builtin_database(renderer: &mut Renderer) -> Result<ObjectDatabase, RenderError> {
    let mut db = ObjectDatabase::new();
    for def in builtin_landmarks() {
        let e = landmark_entry(renderer, def, true)?;
        db.insert(e)
            .map_err(|e| RenderError::Image(format!("{}: {e}", def.name)))?;
    }
    Ok(db)
}

/// Identifies the built-in database's contents without rendering it: SHA-256 (hex, first
/// 16 digits) over every built-in landmark's definition and phrases and the crop settings.
/// Caches of rendered built-in crops are keyed by it.
pub fn builtin_version() -> String {
    use sha2::{Digest, Sha256};
    let mut h = Sha256::new();
    h.update(format!(
        "{BUILTIN_SEED} {BUILTIN_IMAGES} {}",
        super::CROP_SIZE
    ));
    for def in builtin_landmarks() {
        h.update(format!("{def:?}"));
        h.update(database_phrases(def).join("|"));
    }
    h.finalize()
        .iter()
        .take(8)
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// A stable per-name seed (FNV-1a), so one object's crops do not depend on the others.
fn name_seed(name: &str) -> u64 {
    name.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

#[cfg(test)]
mod tests {
    use super::super::MIN_PHRASES;
    use super::*;

    #[test]
    fn every_builtin_landmark_has_enough_distinct_phrases() {
        let all: Vec<&LandmarkDef> = builtin_landmarks();
        assert_eq!(all.len(), 63 + novel_objects().len() - 12);
        for def in &all {
            let p = database_phrases(def);
            assert!(p.len() >= MIN_PHRASES, "{} has {}", def.name, p.len());
            let mut uniq = p.clone();
            uniq.sort();
            uniq.dedup();
            assert_eq!(uniq.len(), p.len(), "{}", def.name);
        }
        // The extra table names only catalogue objects, each once.
        for (i, (n, _)) in EXTRA_PHRASES.iter().enumerate() {
            assert!(CATALOGUE.iter().any(|d| d.name == *n), "{n}");
            assert!(EXTRA_PHRASES[i + 1..].iter().all(|(m, _)| m != n), "{n}");
        }
        assert!(all.iter().all(|d| !is_held_out(d.name)));
    }
}
