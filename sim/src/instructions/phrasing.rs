//! Sentence templates. `{a}` and `{b}` stand for landmark phrases.

use rand::seq::IndexedRandom;

use crate::rng::SimRng;

use super::SegmentKind;

const STRAIGHT: &[&str] = &[
    "go straight and stop before reaching {a}",
    "fly straight towards {a} and stop just before it",
    "head straight for {a} and stop in front of it",
    "go forward until you are just before {a}",
    "move ahead to {a} and stop there",
];
const LEFT: &[&str] = &[
    "turn left towards {a} and go forward until just before it",
    "turn left and fly to {a}",
    "make a left and head towards {a}, stopping before it",
    "turn left to face {a} and fly up to it",
    "go left towards {a} and stop near it",
];
const RIGHT: &[&str] = &[
    "turn right towards {a} and go forward until just before it",
    "turn right and fly to {a}",
    "make a right and head towards {a}, stopping before it",
    "turn right to face {a} and fly up to it",
    "go right towards {a} and stop near it",
];
const BEHIND: &[&str] = &[
    "turn around and go to {a}",
    "turn back towards {a} and stop before it",
    "turn all the way around and fly to {a}",
];
const TOWARDS: &[&str] = &[
    "go to {a}",
    "fly towards {a} and stop before it",
    "stop just before {a}",
    "head to {a}",
];
const PASS_LEFT: &[&str] = &[
    "pass {a} on your left",
    "go past {a} keeping it on your left",
    "fly by {a} with it on your left side",
    "keep {a} to your left as you go past it",
];
const PASS_RIGHT: &[&str] = &[
    "pass {a} on your right",
    "go past {a} keeping it on your right",
    "fly by {a} with it on your right side",
    "keep {a} to your right as you go past it",
];
const BETWEEN: &[&str] = &[
    "go between {a} and {b}",
    "fly between {a} and {b}",
    "pass between {a} and {b}",
    "head through the gap between {a} and {b}",
];
const AROUND_LEFT: &[&str] = &[
    "go around {a} keeping it on your left",
    "circle around {a} to its far side with it on your left",
    "loop around {a}, keeping it to your left",
    "go around {a}",
];
const AROUND_RIGHT: &[&str] = &[
    "go around {a} keeping it on your right",
    "circle around {a} to its far side with it on your right",
    "loop around {a}, keeping it to your right",
    "go around {a}",
];
const CONNECTORS: &[&str] = &["then ", "after that, ", "next, ", "now ", ""];

/// Relative bearing class of a `towards` target.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Turn {
    Straight,
    Left,
    Right,
    Behind,
}

/// Fills a template for `kind` with phrases `a` (and `b`).
pub(super) fn sentence(
    kind: SegmentKind,
    turn: Turn,
    a: &str,
    b: &str,
    rng: &mut SimRng,
) -> String {
    let table = match (kind, turn) {
        (SegmentKind::Towards, Turn::Straight) => pick_table(STRAIGHT, TOWARDS, rng),
        (SegmentKind::Towards, Turn::Left) => pick_table(LEFT, TOWARDS, rng),
        (SegmentKind::Towards, Turn::Right) => pick_table(RIGHT, TOWARDS, rng),
        (SegmentKind::Towards, Turn::Behind) => pick_table(BEHIND, TOWARDS, rng),
        (SegmentKind::PassLeft, _) => PASS_LEFT,
        (SegmentKind::PassRight, _) => PASS_RIGHT,
        (SegmentKind::Between, _) => BETWEEN,
        (SegmentKind::AroundLeft, _) => AROUND_LEFT,
        (SegmentKind::AroundRight, _) => AROUND_RIGHT,
    };
    let t = table.choose(rng).copied().unwrap_or("go to {a}");
    t.replace("{a}", a).replace("{b}", b)
}

/// Mostly the specific table, sometimes the generic one.
fn pick_table(
    specific: &'static [&'static str],
    generic: &'static [&'static str],
    rng: &mut SimRng,
) -> &'static [&'static str] {
    use rand::RngExt;
    if rng.random_bool(0.8) {
        specific
    } else {
        generic
    }
}

/// Joins segment sentences into a paragraph: capitalised sentences with connectors.
pub(super) fn paragraph(sentences: &[String], rng: &mut SimRng) -> String {
    let mut out = String::new();
    for (i, s) in sentences.iter().enumerate() {
        let body = if i == 0 {
            s.clone()
        } else {
            format!("{}{}", CONNECTORS.choose(rng).copied().unwrap_or(""), s)
        };
        if i > 0 {
            out.push(' ');
        }
        out.push_str(&capitalise(&body));
        out.push('.');
    }
    out
}

fn capitalise(s: &str) -> String {
    let mut c = s.chars();
    match c.next() {
        Some(f) => f.to_uppercase().collect::<String>() + c.as_str(),
        None => String::new(),
    }
}
