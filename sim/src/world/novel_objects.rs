//! Procedural landmarks beyond the catalogue, for few-shot grounding (REFERENCE.md A): new
//! kinds of object (archetypes such as a pagoda or a rocket, none of them in the
//! catalogue), each built from primitives in colours, stripes and sizes drawn from a seed,
//! each with six referring phrases.
//!
//! The split is fixed by name: every object of the [`HELD_OUT_ARCHETYPES`] is held out of
//! training (12 objects), so an evaluation on them flies objects whose shape and words no
//! training run has seen. [`novel_objects`] is the set every run uses (seed
//! [`NOVEL_SEED`]); [`generate`] makes other sets for experiments.

use std::sync::LazyLock;

use rand::RngExt;

use super::landmark_def::{LandmarkDef, PartDef, ball, bx, cone, cyl};
use crate::rng::stream;

/// Seed of the set every run uses ([`novel_objects`]).
pub const NOVEL_SEED: u64 = 2020;

/// Variants (colourings, sizes, patterns) generated per archetype.
pub const VARIANTS_PER_ARCHETYPE: usize = 2;

/// Archetypes whose objects are held out of training: their shapes and nouns appear only
/// in evaluation (drif held out a traffic cone, boat, box, stump, tombstone and container).
pub const HELD_OUT_ARCHETYPES: [&str; 6] = [
    "stump",
    "container",
    "pagoda",
    "rocket",
    "hourglass",
    "cairn",
];

/// A generated object.
#[derive(Debug, Clone, PartialEq)]
pub struct NovelObject {
    /// Name, `<colour>-<archetype>` (lower-case, hyphenated), unique in a set.
    pub name: String,
    /// Its archetype (the kind of object).
    pub archetype: &'static str,
    /// Six noun phrases with their article ("the teal pagoda").
    pub phrases: Vec<String>,
    /// Its primitives, at cage scale (metres).
    pub parts: Vec<PartDef>,
    /// Whether it belongs to the held-out split.
    pub held_out: bool,
}

/// How one variant of an archetype looks.
#[derive(Debug, Clone, Copy)]
struct Style {
    /// Main colour (linear RGB).
    primary: [f32; 3],
    /// Accent colour.
    secondary: [f32; 3],
    /// Size factor applied to every dimension.
    s: f64,
    /// Bands or tiers alternate between the two colours.
    striped: bool,
}

impl Style {
    /// The colour of band `i`: alternating when striped, else primary.
    fn band(&self, i: usize) -> [f32; 3] {
        if self.striped && i % 2 == 1 {
            self.secondary
        } else {
            self.primary
        }
    }
}

/// Named colours the generator draws from (linear RGB, 0..1).
const PALETTE: [(&str, [f32; 3]); 14] = [
    ("red", [0.80, 0.08, 0.06]),
    ("orange", [0.95, 0.40, 0.05]),
    ("yellow", [0.95, 0.85, 0.10]),
    ("green", [0.15, 0.55, 0.12]),
    ("lime", [0.55, 0.85, 0.20]),
    ("blue", [0.10, 0.25, 0.85]),
    ("navy", [0.04, 0.06, 0.35]),
    ("purple", [0.50, 0.15, 0.65]),
    ("pink", [0.95, 0.45, 0.70]),
    ("brown", [0.42, 0.25, 0.10]),
    ("white", [0.92, 0.92, 0.90]),
    ("black", [0.05, 0.05, 0.05]),
    ("teal", [0.05, 0.55, 0.55]),
    ("gold", [0.85, 0.65, 0.15]),
];

const GREY: [f32; 3] = [0.50, 0.50, 0.50];

/// A kind of object: its nouns and how to build it.
struct Archetype {
    /// Slug used in names.
    slug: &'static str,
    /// Three nouns that refer to it (none of them a catalogue phrase).
    nouns: [&'static str; 3],
    /// Its parts for a style.
    build: fn(&Style) -> Vec<PartDef>,
}

fn pagoda(t: &Style) -> Vec<PartDef> {
    let s = t.s;
    vec![
        bx(
            0.22 * s,
            0.22 * s,
            0.07 * s,
            [0.0, 0.0, 0.07 * s],
            t.band(0),
        ),
        bx(
            0.17 * s,
            0.17 * s,
            0.07 * s,
            [0.0, 0.0, 0.21 * s],
            t.band(1),
        ),
        bx(
            0.12 * s,
            0.12 * s,
            0.07 * s,
            [0.0, 0.0, 0.35 * s],
            t.band(2),
        ),
        cone(0.16 * s, 0.1 * s, [0.0, 0.0, 0.52 * s], t.secondary),
    ]
}
fn totem(t: &Style) -> Vec<PartDef> {
    let s = t.s;
    let mut parts: Vec<PartDef> = (0..4)
        .map(|i| {
            cyl(
                0.1 * s,
                0.1 * s,
                [0.0, 0.0, (0.1 + 0.2 * i as f64) * s],
                t.band(i),
            )
        })
        .collect();
    parts.push(bx(
        0.22 * s,
        0.04 * s,
        0.03 * s,
        [0.0, 0.0, 0.74 * s],
        t.secondary,
    ));
    parts
}
fn obelisk(t: &Style) -> Vec<PartDef> {
    let s = t.s;
    vec![
        bx(
            0.15 * s,
            0.15 * s,
            0.03 * s,
            [0.0, 0.0, 0.03 * s],
            t.secondary,
        ),
        bx(
            0.08 * s,
            0.08 * s,
            0.45 * s,
            [0.0, 0.0, 0.51 * s],
            t.band(0),
        ),
        cone(0.1 * s, 0.08 * s, [0.0, 0.0, 1.04 * s], t.secondary),
    ]
}
fn lantern(t: &Style) -> Vec<PartDef> {
    let s = t.s;
    vec![
        bx(
            0.14 * s,
            0.14 * s,
            0.02 * s,
            [0.0, 0.0, 0.02 * s],
            t.secondary,
        ),
        bx(0.12 * s, 0.12 * s, 0.16 * s, [0.0, 0.0, 0.2 * s], t.band(0)),
        cone(0.16 * s, 0.07 * s, [0.0, 0.0, 0.43 * s], t.secondary),
        ball(0.03 * s, [0.0, 0.0, 0.52 * s], t.band(1)),
    ]
}
fn buoy(t: &Style) -> Vec<PartDef> {
    let s = t.s;
    vec![
        cone(0.2 * s, 0.2 * s, [0.0, 0.0, 0.2 * s], t.primary),
        cyl(0.15 * s, 0.04 * s, [0.0, 0.0, 0.16 * s], t.band(1)),
        ball(0.06 * s, [0.0, 0.0, 0.44 * s], t.secondary),
    ]
}
fn kiosk(t: &Style) -> Vec<PartDef> {
    let s = t.s;
    vec![
        bx(0.2 * s, 0.16 * s, 0.25 * s, [0.0, 0.0, 0.25 * s], t.primary),
        bx(
            0.26 * s,
            0.22 * s,
            0.03 * s,
            [0.0, 0.0, 0.53 * s],
            t.secondary,
        ),
        bx(
            0.15 * s,
            0.01 * s,
            0.08 * s,
            [0.0, -0.165 * s, 0.3 * s],
            t.band(1),
        ),
    ]
}
fn rocket(t: &Style) -> Vec<PartDef> {
    let s = t.s;
    vec![
        cyl(0.09 * s, 0.15 * s, [0.0, 0.0, 0.21 * s], t.band(0)),
        cyl(0.09 * s, 0.15 * s, [0.0, 0.0, 0.51 * s], t.band(1)),
        cone(0.09 * s, 0.12 * s, [0.0, 0.0, 0.78 * s], t.secondary),
        bx(
            0.17 * s,
            0.015 * s,
            0.06 * s,
            [0.0, 0.0, 0.06 * s],
            t.secondary,
        ),
        bx(
            0.015 * s,
            0.17 * s,
            0.06 * s,
            [0.0, 0.0, 0.06 * s],
            t.secondary,
        ),
    ]
}
fn hourglass(t: &Style) -> Vec<PartDef> {
    let s = t.s;
    vec![
        cyl(0.16 * s, 0.03 * s, [0.0, 0.0, 0.03 * s], t.secondary),
        cyl(0.13 * s, 0.1 * s, [0.0, 0.0, 0.16 * s], t.band(0)),
        cyl(0.04 * s, 0.05 * s, [0.0, 0.0, 0.31 * s], t.band(1)),
        cyl(0.13 * s, 0.1 * s, [0.0, 0.0, 0.46 * s], t.band(0)),
        cyl(0.16 * s, 0.03 * s, [0.0, 0.0, 0.59 * s], t.secondary),
    ]
}
fn snare_drum(t: &Style) -> Vec<PartDef> {
    let s = t.s;
    vec![
        cyl(0.22 * s, 0.14 * s, [0.0, 0.0, 0.14 * s], t.primary),
        cyl(0.23 * s, 0.02 * s, [0.0, 0.0, 0.02 * s], t.secondary),
        cyl(0.23 * s, 0.02 * s, [0.0, 0.0, 0.26 * s], t.secondary),
        cyl(0.225 * s, 0.03 * s, [0.0, 0.0, 0.14 * s], t.band(1)),
    ]
}
fn spool(t: &Style) -> Vec<PartDef> {
    let s = t.s;
    vec![
        cyl(0.2 * s, 0.02 * s, [0.0, 0.0, 0.02 * s], t.secondary),
        cyl(0.11 * s, 0.07 * s, [0.0, 0.0, 0.11 * s], t.band(0)),
        cyl(0.11 * s, 0.07 * s, [0.0, 0.0, 0.25 * s], t.band(1)),
        cyl(0.2 * s, 0.02 * s, [0.0, 0.0, 0.34 * s], t.secondary),
    ]
}
fn chimney(t: &Style) -> Vec<PartDef> {
    let s = t.s;
    vec![
        bx(0.1 * s, 0.1 * s, 0.2 * s, [0.0, 0.0, 0.2 * s], t.band(0)),
        bx(0.1 * s, 0.1 * s, 0.2 * s, [0.0, 0.0, 0.6 * s], t.band(1)),
        bx(
            0.13 * s,
            0.13 * s,
            0.03 * s,
            [0.0, 0.0, 0.83 * s],
            t.secondary,
        ),
    ]
}
fn birdhouse(t: &Style) -> Vec<PartDef> {
    let s = t.s;
    vec![
        cyl(0.025 * s, 0.3 * s, [0.0, 0.0, 0.3 * s], GREY),
        bx(0.12 * s, 0.12 * s, 0.1 * s, [0.0, 0.0, 0.7 * s], t.band(0)),
        bx(
            0.04 * s,
            0.005 * s,
            0.04 * s,
            [0.0, -0.125 * s, 0.72 * s],
            t.band(1),
        ),
        cone(0.16 * s, 0.08 * s, [0.0, 0.0, 0.88 * s], t.secondary),
    ]
}
fn robot(t: &Style) -> Vec<PartDef> {
    let s = t.s;
    vec![
        cyl(0.04 * s, 0.12 * s, [0.07 * s, 0.0, 0.12 * s], GREY),
        cyl(0.04 * s, 0.12 * s, [-0.07 * s, 0.0, 0.12 * s], GREY),
        bx(
            0.13 * s,
            0.09 * s,
            0.14 * s,
            [0.0, 0.0, 0.38 * s],
            t.band(0),
        ),
        bx(
            0.08 * s,
            0.08 * s,
            0.07 * s,
            [0.0, 0.0, 0.6 * s],
            t.secondary,
        ),
        bx(
            0.14 * s,
            0.095 * s,
            0.03 * s,
            [0.0, 0.0, 0.38 * s],
            t.band(1),
        ),
    ]
}
fn stump(t: &Style) -> Vec<PartDef> {
    let s = t.s;
    vec![
        cyl(0.18 * s, 0.12 * s, [0.0, 0.0, 0.12 * s], t.primary),
        cyl(0.17 * s, 0.01 * s, [0.0, 0.0, 0.245 * s], t.secondary),
        cyl(0.185 * s, 0.03 * s, [0.0, 0.0, 0.1 * s], t.band(1)),
        bx(
            0.26 * s,
            0.04 * s,
            0.03 * s,
            [0.0, 0.0, 0.03 * s],
            t.primary,
        ),
    ]
}
fn cairn(t: &Style) -> Vec<PartDef> {
    let s = t.s;
    vec![
        ball(0.18 * s, [0.0, 0.0, 0.15 * s], t.band(0)),
        ball(0.13 * s, [0.0, 0.0, 0.38 * s], t.band(1)),
        ball(0.09 * s, [0.0, 0.0, 0.56 * s], t.band(0)),
        ball(0.06 * s, [0.0, 0.0, 0.69 * s], t.secondary),
    ]
}
fn goblet(t: &Style) -> Vec<PartDef> {
    let s = t.s;
    vec![
        cyl(0.12 * s, 0.02 * s, [0.0, 0.0, 0.02 * s], t.secondary),
        cyl(0.025 * s, 0.12 * s, [0.0, 0.0, 0.16 * s], t.secondary),
        cyl(0.13 * s, 0.1 * s, [0.0, 0.0, 0.38 * s], t.band(0)),
        cyl(0.135 * s, 0.02 * s, [0.0, 0.0, 0.46 * s], t.band(1)),
    ]
}
fn candle(t: &Style) -> Vec<PartDef> {
    let s = t.s;
    vec![
        cyl(0.14 * s, 0.02 * s, [0.0, 0.0, 0.02 * s], t.secondary),
        cyl(0.09 * s, 0.12 * s, [0.0, 0.0, 0.16 * s], t.band(0)),
        cyl(0.09 * s, 0.12 * s, [0.0, 0.0, 0.4 * s], t.band(1)),
        cone(0.035 * s, 0.05 * s, [0.0, 0.0, 0.57 * s], [0.95, 0.75, 0.1]),
    ]
}
fn gazebo(t: &Style) -> Vec<PartDef> {
    let s = t.s;
    let mut parts = vec![cyl(0.3 * s, 0.02 * s, [0.0, 0.0, 0.02 * s], t.secondary)];
    for (i, (x, y)) in [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)]
        .into_iter()
        .enumerate()
    {
        parts.push(cyl(
            0.02 * s,
            0.25 * s,
            [0.18 * s * x, 0.18 * s * y, 0.27 * s],
            t.band(i + 1),
        ));
    }
    parts.push(cone(0.32 * s, 0.12 * s, [0.0, 0.0, 0.64 * s], t.primary));
    parts
}
fn container(t: &Style) -> Vec<PartDef> {
    let s = t.s;
    let mut parts = vec![bx(
        0.36 * s,
        0.15 * s,
        0.16 * s,
        [0.0, 0.0, 0.16 * s],
        t.primary,
    )];
    let ribs = if t.striped { 3 } else { 1 };
    for i in 0..ribs {
        let x = if ribs == 1 {
            0.355 * s
        } else {
            (-0.24 + 0.24 * i as f64) * s
        };
        parts.push(bx(
            0.012 * s,
            0.155 * s,
            0.165 * s,
            [x, 0.0, 0.16 * s],
            t.secondary,
        ));
    }
    parts
}
fn podium(t: &Style) -> Vec<PartDef> {
    let s = t.s;
    vec![
        bx(
            0.12 * s,
            0.12 * s,
            0.15 * s,
            [0.0, 0.0, 0.15 * s],
            t.primary,
        ),
        bx(
            0.12 * s,
            0.12 * s,
            0.1 * s,
            [0.24 * s, 0.0, 0.1 * s],
            t.band(1),
        ),
        bx(
            0.12 * s,
            0.12 * s,
            0.07 * s,
            [-0.24 * s, 0.0, 0.07 * s],
            t.secondary,
        ),
    ]
}

/// Every archetype, in generation order.
const ARCHETYPES: [Archetype; 20] = [
    Archetype {
        slug: "pagoda",
        nouns: ["pagoda", "tiered tower", "temple"],
        build: pagoda,
    },
    Archetype {
        slug: "totem",
        nouns: ["totem", "totem pole", "carved pole"],
        build: totem,
    },
    Archetype {
        slug: "obelisk",
        nouns: ["obelisk", "stone needle", "spire"],
        build: obelisk,
    },
    Archetype {
        slug: "lantern",
        nouns: ["lantern", "paper lantern", "glowing box"],
        build: lantern,
    },
    Archetype {
        slug: "buoy",
        nouns: ["buoy", "marker buoy", "float"],
        build: buoy,
    },
    Archetype {
        slug: "kiosk",
        nouns: ["kiosk", "newsstand", "stall"],
        build: kiosk,
    },
    Archetype {
        slug: "rocket",
        nouns: ["rocket", "space rocket", "missile"],
        build: rocket,
    },
    Archetype {
        slug: "hourglass",
        nouns: ["hourglass", "sand timer", "egg timer"],
        build: hourglass,
    },
    Archetype {
        slug: "snare-drum",
        nouns: ["snare drum", "bass drum", "big drum"],
        build: snare_drum,
    },
    Archetype {
        slug: "spool",
        nouns: ["spool", "cable reel", "bobbin"],
        build: spool,
    },
    Archetype {
        slug: "chimney",
        nouns: ["chimney", "smokestack", "flue"],
        build: chimney,
    },
    Archetype {
        slug: "birdhouse",
        nouns: ["birdhouse", "bird box", "nest box"],
        build: birdhouse,
    },
    Archetype {
        slug: "robot",
        nouns: ["robot", "droid", "android"],
        build: robot,
    },
    Archetype {
        slug: "stump",
        nouns: ["stump", "tree stump", "log stump"],
        build: stump,
    },
    Archetype {
        slug: "cairn",
        nouns: ["cairn", "stone stack", "pile of stones"],
        build: cairn,
    },
    Archetype {
        slug: "goblet",
        nouns: ["goblet", "chalice", "trophy"],
        build: goblet,
    },
    Archetype {
        slug: "candle",
        nouns: ["candle", "wax candle", "giant candle"],
        build: candle,
    },
    Archetype {
        slug: "gazebo",
        nouns: ["gazebo", "pavilion", "bandstand"],
        build: gazebo,
    },
    Archetype {
        slug: "container",
        nouns: ["shipping container", "container", "cargo container"],
        build: container,
    },
    Archetype {
        slug: "podium",
        nouns: ["podium", "winners podium", "stepped stage"],
        build: podium,
    },
];

/// Generates the set for `seed`: [`VARIANTS_PER_ARCHETYPE`] objects of every archetype, in
/// distinct main colours, sizes 0.85-1.2 of the archetype's, the second variant striped.
pub fn generate(seed: u64) -> Vec<NovelObject> {
    let mut rng = stream(seed, crate::rng::streams::NOVEL_OBJECTS);
    let mut out = Vec::with_capacity(ARCHETYPES.len() * VARIANTS_PER_ARCHETYPE);
    for a in &ARCHETYPES {
        let mut used: Vec<usize> = Vec::new();
        for v in 0..VARIANTS_PER_ARCHETYPE {
            let p = loop {
                let i = rng.random_range(0..PALETTE.len());
                if !used.contains(&i) {
                    break i;
                }
            };
            used.push(p);
            let q = loop {
                let i = rng.random_range(0..PALETTE.len());
                if i != p {
                    break i;
                }
            };
            let style = Style {
                primary: PALETTE[p].1,
                secondary: PALETTE[q].1,
                s: rng.random_range(0.85..1.2),
                striped: v % 2 == 1,
            };
            let colour = PALETTE[p].0;
            let mut phrases = Vec::with_capacity(6);
            for n in a.nouns {
                phrases.push(format!("the {colour} {n}"));
            }
            for n in a.nouns {
                phrases.push(format!("the {n}"));
            }
            out.push(NovelObject {
                name: format!("{colour}-{}", a.slug),
                archetype: a.slug,
                phrases,
                parts: (a.build)(&style),
                held_out: HELD_OUT_ARCHETYPES.contains(&a.slug),
            });
        }
    }
    out
}

/// The set every run uses (seed [`NOVEL_SEED`]), as landmark definitions, training
/// objects and held-out ones interleaved in generation order.
pub fn novel_objects() -> &'static [LandmarkDef] {
    static SET: LazyLock<Vec<LandmarkDef>> = LazyLock::new(|| {
        // Generated once per process and never freed, like the catalogue: the landmark
        // definitions are `'static` everywhere else.
        generate(NOVEL_SEED)
            .into_iter()
            .map(|o| LandmarkDef {
                name: Box::leak(o.name.into_boxed_str()),
                phrases: Box::leak(
                    o.phrases
                        .into_iter()
                        .map(|p| &*Box::leak(p.into_boxed_str()))
                        .collect::<Vec<&'static str>>()
                        .into_boxed_slice(),
                ),
                parts: Box::leak(o.parts.into_boxed_slice()),
            })
            .collect()
    });
    &SET
}

/// Whether `name` is a novel object of the held-out split (its archetype, the part of the
/// name after the colour, is one of [`HELD_OUT_ARCHETYPES`]).
pub fn is_held_out(name: &str) -> bool {
    novel_objects().iter().any(|d| d.name == name)
        && name
            .split_once('-')
            .is_some_and(|(_, archetype)| HELD_OUT_ARCHETYPES.contains(&archetype))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::landmarks::CATALOGUE;

    #[test]
    fn the_set_is_well_formed_and_unlike_the_catalogue() {
        let set = novel_objects();
        assert_eq!(set.len(), ARCHETYPES.len() * VARIANTS_PER_ARCHETYPE);
        let mut names = std::collections::BTreeSet::new();
        let catalogue_phrases: Vec<&str> = CATALOGUE
            .iter()
            .flat_map(|d| d.phrases.iter().copied())
            .collect();
        for def in set {
            assert!(names.insert(def.name), "duplicate {}", def.name);
            assert!(CATALOGUE.iter().all(|c| c.name != def.name));
            assert!(def.phrases.len() >= 5, "{}", def.name);
            for p in def.phrases {
                assert!(p.starts_with("the "), "{p}");
                assert!(!catalogue_phrases.contains(p), "{p} is a catalogue phrase");
            }
            // The catalogue's size limits (cage metres), so layouts and paths fit as before.
            let r = def.footprint_radius();
            assert!((0.05..=0.55).contains(&r), "{} footprint {r}", def.name);
            let h = def.height();
            assert!((0.1..=1.6).contains(&h), "{} height {h}", def.name);
        }
        let held: Vec<&str> = set
            .iter()
            .filter(|d| is_held_out(d.name))
            .map(|d| d.name)
            .collect();
        assert_eq!(
            held.len(),
            HELD_OUT_ARCHETYPES.len() * VARIANTS_PER_ARCHETYPE
        );
        assert!(held.len() >= 8);
        // No held-out noun names a training object.
        for d in set.iter().filter(|d| !is_held_out(d.name)) {
            for h in &held {
                let noun = h.split_once('-').map_or("", |(_, a)| a);
                assert!(
                    !d.phrases.iter().any(|p| p.contains(noun)),
                    "{} vs {h}",
                    d.name
                );
            }
        }
    }

    #[test]
    fn generation_is_a_function_of_the_seed() {
        assert_eq!(generate(7), generate(7));
        assert_ne!(generate(7), generate(8));
        let names: Vec<String> = generate(NOVEL_SEED).into_iter().map(|o| o.name).collect();
        let set: Vec<&str> = novel_objects().iter().map(|d| d.name).collect();
        assert_eq!(names, set);
        // Two variants of an archetype differ in colour, so in name and phrases.
        for pair in generate(3).chunks(2) {
            assert_ne!(pair[0].name, pair[1].name);
            assert_eq!(pair[0].archetype, pair[1].archetype);
        }
    }
}
