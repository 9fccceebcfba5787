//! Character n-gram features of a phrase: the input of the phrase embedding, chosen so a
//! word never seen in training still has features (its n-grams overlap the words it
//! resembles, as fastText's subword vectors do) where a word vocabulary would give it none.
//!
//! Each word is wrapped in `<` `>` and cut into its 2-, 3- and 4-grams, each hashed
//! (FNV-1a) into one of [`BUCKETS`] counts; articles are dropped (they name no object) and
//! the vector is scaled to unit length.

/// Length of the feature vector.
pub const BUCKETS: usize = 512;

/// Words that carry no identity.
const STOP_WORDS: [&str; 4] = ["the", "a", "an", "of"];

fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// The unit-length n-gram count vector of `phrase` (all zeros for a phrase of stop words
/// only).
pub fn ngram_features(phrase: &str) -> Vec<f32> {
    let mut v = vec![0.0f32; BUCKETS];
    let lower = phrase.to_lowercase();
    for word in lower
        .split(|c: char| !c.is_alphanumeric())
        .filter(|w| !w.is_empty() && !STOP_WORDS.contains(w))
    {
        let wrapped: Vec<char> = std::iter::once('<')
            .chain(word.chars())
            .chain(std::iter::once('>'))
            .collect();
        for n in 2..=4 {
            for gram in wrapped.windows(n) {
                let s: String = gram.iter().collect();
                v[(fnv1a(s.as_bytes()) % BUCKETS as u64) as usize] += 1.0;
            }
        }
    }
    let norm = v.iter().map(|x| x * x).sum::<f32>().sqrt();
    if norm > 0.0 {
        v.iter_mut().for_each(|x| *x /= norm);
    }
    v
}

/// Cosine similarity of two unit vectors.
pub fn cosine(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn articles_do_not_count_and_unseen_words_still_have_features() {
        assert_eq!(
            ngram_features("the red stump"),
            ngram_features("Red  stump")
        );
        assert!(ngram_features("the").iter().all(|&x| x == 0.0));
        let zorbifex = ngram_features("the zorbifex");
        assert!((cosine(&zorbifex, &zorbifex) - 1.0).abs() < 1e-5);
    }

    #[test]
    fn shared_words_and_word_pieces_are_close() {
        let stump = ngram_features("the stump");
        let tree_stump = ngram_features("the tree stump");
        let stumps = ngram_features("the stumps");
        let rocket = ngram_features("the rocket");
        assert!(cosine(&stump, &tree_stump) > cosine(&stump, &rocket) + 0.3);
        // A plural never seen shares most n-grams with its singular.
        assert!(cosine(&stump, &stumps) > 0.6, "{}", cosine(&stump, &stumps));
        assert!(cosine(&stump, &rocket) < 0.3);
    }
}
