//! Reference spotting (REFERENCE.md A2): the noun chunks of an instruction that name
//! objects are found and each replaced by a placeholder token, so the instruction encoder
//! sees where an object is mentioned but never which one (identity comes from the object
//! database through alignment).
//!
//! A chunk starts after an article and runs over at most [`MAX_WORDS`] words, stopping at
//! words that carry direction or sequence. Each chunk is scored by a phrase affinity (for
//! example the best cosine between its n-gram features and the database's phrases); the
//! longest chunk at an article whose affinity reaches the threshold becomes a reference.

/// The token that stands for a spotted reference.
pub const PLACEHOLDER: &str = "<obj>";
/// Most words in a reference after its article.
pub const MAX_WORDS: usize = 4;

const ARTICLES: [&str; 3] = ["the", "a", "an"];
/// Words that end a noun chunk: directions, relations and sequence words of the
/// instruction language, and punctuation-split conjunctions.
const BOUNDARIES: [&str; 30] = [
    "and", "then", "to", "of", "until", "before", "after", "past", "around", "towards", "toward",
    "between", "at", "on", "in", "by", "left", "right", "side", "front", "behind", "near", "stop",
    "go", "fly", "turn", "with", "from", "into", "reaching",
];

/// A spotted reference.
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    /// The chunk's words (without the article).
    pub text: String,
    /// Index of its first word in the instruction's words (after the article).
    pub word: usize,
    /// Its affinity.
    pub affinity: f32,
}

/// An instruction with its references replaced.
#[derive(Debug, Clone, PartialEq)]
pub struct Spotted {
    /// The words, each reference (article included) replaced by [`PLACEHOLDER`].
    pub text: String,
    /// The references in order; the i-th placeholder stands for the i-th.
    pub references: Vec<Reference>,
}

/// The instruction's lower-case words, punctuation split off as its own words.
fn words(instruction: &str) -> Vec<String> {
    let mut out = Vec::new();
    for raw in instruction.split_whitespace() {
        let mut cur = String::new();
        for c in raw.chars().flat_map(char::to_lowercase) {
            if c.is_alphanumeric() || c == '\'' || c == '-' {
                cur.push(c);
            } else {
                if !cur.is_empty() {
                    out.push(std::mem::take(&mut cur));
                }
                out.push(c.to_string());
            }
        }
        if !cur.is_empty() {
            out.push(cur);
        }
    }
    out
}

fn is_boundary(w: &str) -> bool {
    BOUNDARIES.contains(&w) || ARTICLES.contains(&w) || !w.chars().any(char::is_alphanumeric)
}

/// Spots the references of `instruction`: at each article, the longest following chunk
/// (1 to [`MAX_WORDS`] words, none a boundary word) whose `affinity` is at least
/// `threshold`.
pub fn spot(instruction: &str, affinity: impl Fn(&str) -> f32, threshold: f32) -> Spotted {
    let ws = words(instruction);
    let mut text: Vec<String> = Vec::with_capacity(ws.len());
    let mut references = Vec::new();
    let mut i = 0;
    while i < ws.len() {
        if ARTICLES.contains(&ws[i].as_str()) {
            let start = i + 1;
            let mut end = start;
            while end < ws.len() && end - start < MAX_WORDS && !is_boundary(&ws[end]) {
                end += 1;
            }
            let best = (start + 1..=end).rev().find_map(|e| {
                let chunk = ws[start..e].join(" ");
                let a = affinity(&chunk);
                (a >= threshold).then_some((e, chunk, a))
            });
            if let Some((e, chunk, a)) = best {
                references.push(Reference {
                    text: chunk,
                    word: start,
                    affinity: a,
                });
                text.push(PLACEHOLDER.to_string());
                i = e;
                continue;
            }
        }
        text.push(ws[i].clone());
        i += 1;
    }
    Spotted {
        text: text.join(" "),
        references,
    }
}

/// The affinity of a chunk to a set of database phrases: the best cosine between their
/// character n-gram features (articles ignored), 0..1.
pub fn ngram_affinity(phrases: &[String]) -> impl Fn(&str) -> f32 + use<> {
    use super::char_ngrams::{cosine, ngram_features};
    let features: Vec<Vec<f32>> = phrases.iter().map(|p| ngram_features(p)).collect();
    move |chunk: &str| {
        let f = ngram_features(chunk);
        features.iter().map(|p| cosine(&f, p)).fold(0.0, f32::max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn database() -> Vec<String> {
        [
            "the planter",
            "the plant pot",
            "the navy stump",
            "the stump",
            "the red pagoda",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect()
    }

    #[test]
    fn object_chunks_become_placeholders_and_directions_stay() {
        let f = ngram_affinity(&database());
        let s = spot(
            "Go straight and stop before reaching the planter, then turn left around the navy stump.",
            &f,
            0.6,
        );
        assert_eq!(
            s.text,
            "go straight and stop before reaching <obj> , then turn left around <obj> ."
        );
        let refs: Vec<&str> = s.references.iter().map(|r| r.text.as_str()).collect();
        assert_eq!(refs, ["planter", "navy stump"]);
        assert!(s.references.iter().all(|r| r.affinity >= 0.6));
    }

    #[test]
    fn unknown_chunks_are_left_alone_and_the_longest_match_wins() {
        let f = ngram_affinity(&database());
        // "the left" is a direction, not an object; "a zebra" matches nothing.
        let s = spot("fly to the left of a zebra", &f, 0.6);
        assert_eq!(s.text, "fly to the left of a zebra");
        assert!(s.references.is_empty());
        // An unseen plural still matches its object's phrase through shared n-grams.
        let s = spot("pass the stumps", &f, 0.6);
        assert_eq!(s.text, "pass <obj>");
        // With a hand-made affinity the longest accepted chunk is taken.
        let s = spot(
            "the red pagoda roof",
            |c| if c == "red pagoda" { 1.0 } else { 0.0 },
            0.5,
        );
        assert_eq!(s.text, "<obj> roof");
        assert_eq!(s.references[0].word, 1);
    }
}
