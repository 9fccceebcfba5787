//! The instruction encoder of PVN2 (REFERENCE.md A): a tokenizer and a vocabulary built from
//! the training instructions, word embeddings (50-d) and an LSTM whose final hidden state
//! (50-d) is the sentence embedding. A word the vocabulary has not seen maps to one unknown
//! token: an instruction never fails to encode.

use std::collections::HashMap;

use burn::module::Module;
use burn::nn::{Embedding, EmbeddingConfig, Lstm, LstmConfig};
use burn::tensor::{Device, Int, Tensor, TensorData};
use serde::{Deserialize, Serialize};

/// The id of the unknown-word token (also what an empty instruction encodes to).
pub const UNKNOWN: usize = 0;

/// Lower-case words of `text`: runs of letters, digits and apostrophes.
pub fn tokenize(text: &str) -> Vec<String> {
    text.split(|c: char| !(c.is_alphanumeric() || c == '\''))
        .map(|w| w.trim_matches('\'').to_lowercase())
        .filter(|w| !w.is_empty())
        .collect()
}

/// Words and their ids; id 0 is the unknown word.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Vocabulary {
    /// The words, by id (`words[0]` is `"<unk>"`).
    pub words: Vec<String>,
    #[serde(skip)]
    index: HashMap<String, usize>,
}

impl Vocabulary {
    /// The vocabulary of `instructions`: every word seen at least `min_count` times, most
    /// frequent first (ties alphabetical, so the same data gives the same ids).
    pub fn build<'a>(instructions: impl IntoIterator<Item = &'a str>, min_count: usize) -> Self {
        let mut counts: HashMap<String, usize> = HashMap::new();
        for text in instructions {
            for w in tokenize(text) {
                *counts.entry(w).or_default() += 1;
            }
        }
        let mut words: Vec<(String, usize)> = counts
            .into_iter()
            .filter(|(_, n)| *n >= min_count.max(1))
            .collect();
        words.sort_by(|a, b| b.1.cmp(&a.1).then_with(|| a.0.cmp(&b.0)));
        Self::from_words(
            std::iter::once("<unk>".to_string())
                .chain(words.into_iter().map(|(w, _)| w))
                .collect(),
        )
    }

    /// A vocabulary from its word list (as stored in a checkpoint).
    pub fn from_words(words: Vec<String>) -> Self {
        let index = words
            .iter()
            .enumerate()
            .map(|(i, w)| (w.clone(), i))
            .collect();
        Self { words, index }
    }

    /// Rebuilds the lookup after deserialising.
    pub fn reindexed(self) -> Self {
        Self::from_words(self.words)
    }

    /// Number of ids, the unknown word included.
    pub fn len(&self) -> usize {
        self.words.len()
    }

    /// Whether only the unknown word is known.
    pub fn is_empty(&self) -> bool {
        self.words.len() <= 1
    }

    /// The words of `text` this vocabulary does not know (each once, in order of appearance):
    /// they encode as [`UNKNOWN`].
    pub fn unknown_words(&self, text: &str) -> Vec<String> {
        let mut out: Vec<String> = Vec::new();
        for w in tokenize(text) {
            if !self.index.contains_key(&w) && !out.contains(&w) {
                out.push(w);
            }
        }
        out
    }

    /// The ids of `text`'s words (unknown words as [`UNKNOWN`]); at least one id.
    pub fn encode(&self, text: &str) -> Vec<usize> {
        let ids: Vec<usize> = tokenize(text)
            .iter()
            .map(|w| self.index.get(w).copied().unwrap_or(UNKNOWN))
            .collect();
        if ids.is_empty() { vec![UNKNOWN] } else { ids }
    }
}

/// Sizes of the text encoder.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TextEncoderConfig {
    /// Vocabulary size (ids).
    pub vocabulary: usize,
    /// Word embedding size (drif: 50).
    pub embedding: usize,
    /// Sentence embedding size, the LSTM's hidden state (drif: 50).
    pub hidden: usize,
}

impl TextEncoderConfig {
    /// drif's sizes for a vocabulary of `vocabulary` ids.
    pub fn new(vocabulary: usize) -> Self {
        Self {
            vocabulary: vocabulary.max(1),
            embedding: 50,
            hidden: 50,
        }
    }

    /// The encoder with fresh weights on `device`.
    pub fn init(&self, device: &Device) -> TextEncoder {
        TextEncoder {
            embedding: EmbeddingConfig::new(self.vocabulary, self.embedding).init(device),
            lstm: LstmConfig::new(self.embedding, self.hidden, true).init(device),
        }
    }
}

/// Word embeddings and an LSTM.
#[derive(Module, Debug)]
pub struct TextEncoder {
    embedding: Embedding,
    lstm: Lstm,
}

impl TextEncoder {
    /// Sentence embeddings `[batch, hidden]` of token-id sequences (each at least one id):
    /// the LSTM's hidden state after each sequence's last word. Shorter sequences are padded,
    /// and the LSTM reads left to right, so padding never changes an embedding.
    pub fn forward(&self, sentences: &[Vec<usize>], device: &Device) -> Tensor<2> {
        let b = sentences.len().max(1);
        let t = sentences.iter().map(Vec::len).max().unwrap_or(1).max(1);
        let mut ids = vec![UNKNOWN as i64; b * t];
        let mut last = vec![0i64; b];
        for (i, s) in sentences.iter().enumerate() {
            for (j, id) in s.iter().enumerate() {
                ids[i * t + j] = *id as i64;
            }
            last[i] = s.len().saturating_sub(1) as i64;
        }
        let ids = Tensor::<2, Int>::from_data(TensorData::new(ids, [b, t]), device);
        let (out, _) = self.lstm.forward(self.embedding.forward(ids), None);
        let h = out.dims()[2];
        let at: Vec<i64> = last
            .iter()
            .flat_map(|l| std::iter::repeat_n(*l, h))
            .collect();
        let at = Tensor::<3, Int>::from_data(TensorData::new(at, [b, 1, h]), device);
        out.gather(1, at).reshape([b, h])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        crate::tensors::to_vec(t).unwrap_or_default()
    }

    #[test]
    fn the_vocabulary_comes_from_the_instructions_and_unknown_words_do_not_fail() {
        let v = Vocabulary::build(
            [
                "Go straight and stop before reaching the planter.",
                "go left around the planter, then stop",
            ],
            1,
        );
        assert_eq!(v.words[0], "<unk>");
        // Most frequent first: "go", "planter", "stop", "the" appear twice.
        assert_eq!(&v.words[1..5], &["go", "planter", "stop", "the"]);
        let ids = v.encode("Go to the TOMBSTONE");
        assert_eq!(ids.len(), 4);
        assert_eq!(ids[0], 1);
        assert_eq!(ids[1], UNKNOWN);
        assert_eq!(ids[3], UNKNOWN);
        assert_eq!(v.encode("?!"), vec![UNKNOWN]);
        // Stored as its word list, rebuilt identically.
        let json = serde_json::to_string(&v).unwrap_or_default();
        let back: Vocabulary = serde_json::from_str::<Vocabulary>(&json)
            .map(Vocabulary::reindexed)
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(
            back.encode("stop at the planter"),
            v.encode("stop at the planter")
        );
    }

    #[test]
    fn sentence_embeddings_ignore_padding() {
        let device = Device::flex();
        let v = Vocabulary::build(["fly to the red box and stop", "stop"], 1);
        let enc =
            crate::seeded_init::seeded(&device, 1, |d| TextEncoderConfig::new(v.len()).init(d));
        let long = v.encode("fly to the red box and stop");
        let short = v.encode("stop near a tombstone");
        let alone = values(enc.forward(std::slice::from_ref(&short), &device));
        let batch = values(enc.forward(&[long, short], &device));
        assert_eq!(alone.len(), 50);
        assert_eq!(batch.len(), 100);
        for (a, b) in alone.iter().zip(&batch[50..]) {
            assert!((a - b).abs() < 1e-6, "{a} vs {b}");
        }
        assert!(
            batch[..50]
                .iter()
                .zip(&batch[50..])
                .any(|(a, b)| (a - b).abs() > 1e-4)
        );
    }
}
