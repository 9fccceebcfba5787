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
    "go around {a} counter-clockwise",
];
const AROUND_RIGHT: &[&str] = &[
    "go around {a} keeping it on your right",
    "circle around {a} to its far side with it on your right",
    "loop around {a}, keeping it to your right",
    "go around {a} clockwise",
];
/// Turn phrases put before a pass, between or around sentence whose landmark is out of view.
const TURN_FIRST_LEFT: &[&str] = &["turn left and ", "turn to your left and "];
const TURN_FIRST_RIGHT: &[&str] = &["turn right and ", "turn to your right and "];
const TURN_FIRST_BEHIND: &[&str] = &["turn around and ", "turn back and "];
const CONNECTORS: &[&str] = &["then ", "after that, ", "next, ", "now ", ""];

/// Relative bearing class of a segment's target as the drone starts the segment.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Turn {
    Straight,
    Left,
    Right,
    Behind,
}

impl Turn {
    /// The class of a target at `bearing` radians (positive: to the left).
    pub(super) fn of_bearing(bearing: f64) -> Self {
        if bearing.abs() < 0.35 {
            Turn::Straight
        } else if bearing.abs() > 2.4 {
            Turn::Behind
        } else if bearing > 0.0 {
            Turn::Left
        } else {
            Turn::Right
        }
    }
}

/// Fills a template for `kind` with phrases `a` (and `b`). `turn` is where the target lies;
/// `in_view` whether the camera sees it as the segment starts. A target out of view always
/// gets words that say which way to turn, so the sentence alone fixes the path.
pub(super) fn sentence(
    kind: SegmentKind,
    turn: Turn,
    in_view: bool,
    a: &str,
    b: &str,
    rng: &mut SimRng,
) -> String {
    let towards = |specific, rng: &mut SimRng| {
        if in_view {
            pick_table(specific, TOWARDS, rng)
        } else {
            specific
        }
    };
    let table = match (kind, turn) {
        (SegmentKind::Towards, Turn::Straight) => towards(STRAIGHT, rng),
        (SegmentKind::Towards, Turn::Left) => towards(LEFT, rng),
        (SegmentKind::Towards, Turn::Right) => towards(RIGHT, rng),
        (SegmentKind::Towards, Turn::Behind) => towards(BEHIND, rng),
        (SegmentKind::PassLeft, _) => PASS_LEFT,
        (SegmentKind::PassRight, _) => PASS_RIGHT,
        (SegmentKind::Between, _) => BETWEEN,
        (SegmentKind::AroundLeft, _) => AROUND_LEFT,
        (SegmentKind::AroundRight, _) => AROUND_RIGHT,
    };
    let prefix = match (kind, in_view, turn) {
        (SegmentKind::Towards, _, _) | (_, true, _) => "",
        (_, false, Turn::Behind) => TURN_FIRST_BEHIND.choose(rng).copied().unwrap_or(""),
        (_, false, Turn::Right) => TURN_FIRST_RIGHT.choose(rng).copied().unwrap_or(""),
        // Out of view is never straight ahead; left is the remaining side.
        (_, false, _) => TURN_FIRST_LEFT.choose(rng).copied().unwrap_or(""),
    };
    let t = table.choose(rng).copied().unwrap_or("go to {a}");
    format!("{prefix}{}", t.replace("{a}", a).replace("{b}", b))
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Every table of one meaning, by the direction it names.
    fn direction_tables() -> Vec<(&'static str, &'static [&'static str])> {
        vec![
            ("straight", STRAIGHT),
            ("left", LEFT),
            ("right", RIGHT),
            ("behind", BEHIND),
            ("pass left", PASS_LEFT),
            ("pass right", PASS_RIGHT),
            ("between", BETWEEN),
            ("around left", AROUND_LEFT),
            ("around right", AROUND_RIGHT),
            ("turn first left", TURN_FIRST_LEFT),
            ("turn first right", TURN_FIRST_RIGHT),
            ("turn first behind", TURN_FIRST_BEHIND),
        ]
    }

    #[test]
    fn no_template_is_shared_by_two_directions() {
        let tables = direction_tables();
        for (i, (na, a)) in tables.iter().enumerate() {
            for (nb, b) in &tables[i + 1..] {
                for t in *a {
                    assert!(!b.contains(t), "{t:?} is in both {na} and {nb}");
                }
            }
            // The generic "towards" words name no direction, so they may stand for any
            // turn only when the target is in view; no directional table holds them.
            for t in TOWARDS {
                assert!(!a.contains(t), "{t:?} of the generic table is in {na}");
            }
        }
    }

    #[test]
    fn a_target_out_of_view_always_gets_turn_words() {
        let mut rng = crate::rng::stream(3, 1);
        for _ in 0..200 {
            for (kind, turn, words) in [
                (SegmentKind::Towards, Turn::Behind, "turn"),
                (SegmentKind::Towards, Turn::Left, "left"),
                (SegmentKind::PassLeft, Turn::Behind, "turn"),
                (SegmentKind::Between, Turn::Right, "turn"),
                (SegmentKind::AroundRight, Turn::Left, "turn"),
            ] {
                let s = sentence(kind, turn, false, "the tree", "the box", &mut rng);
                assert!(s.contains(words), "{kind:?} {turn:?}: {s}");
            }
        }
        // In view, the pass words need no turn.
        let s = sentence(
            SegmentKind::PassLeft,
            Turn::Left,
            true,
            "the tree",
            "",
            &mut rng,
        );
        assert!(!s.starts_with("turn"), "{s}");
    }
}
