//! The phrase embedding of few-shot grounding: character n-gram features
//! ([`super::char_ngrams`]) through a small MLP (512 -> 64, tanh, -> 32), trained with the
//! triplet loss ([`super::triplet`]) so that the phrases of one object lie close together.
//! Words never seen in training still embed near the words whose pieces they share, which
//! is what lets `P(o | reference)` pick an object added to the database after training.

use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::activation::tanh;
use burn::tensor::{Device, Tensor, TensorData};
use rand::RngExt;
use rand::seq::SliceRandom;

use aviary_proto::FieldError;
use aviary_sim::rng::stream;

use super::char_ngrams::{BUCKETS, ngram_features};
use super::triplet::triplet_loss;
use crate::LearnError;
use crate::tensors::to_vec;

/// Hidden width.
pub const HIDDEN: usize = 64;
/// Embedding length.
pub const EMBEDDING: usize = 32;

/// The network.
#[derive(Module, Debug)]
pub struct PhraseEmbedding {
    fc1: Linear,
    fc2: Linear,
}

/// The n-gram features of `phrases` as a `[n, BUCKETS]` batch.
pub fn feature_batch(phrases: &[&str], device: &Device) -> Tensor<2> {
    let data: Vec<f32> = phrases.iter().flat_map(|p| ngram_features(p)).collect();
    Tensor::from_data(TensorData::new(data, [phrases.len(), BUCKETS]), device)
}

impl PhraseEmbedding {
    /// The `architecture` name of its checkpoints (a network of fixed sizes).
    pub const ARCHITECTURE: &str = "phrase-embedding";

    /// Fresh weights on `device` (seed them with [`crate::seeded_init::seeded`]).
    pub fn new(device: &Device) -> Self {
        Self {
            fc1: LinearConfig::new(BUCKETS, HIDDEN).init(device),
            fc2: LinearConfig::new(HIDDEN, EMBEDDING).init(device),
        }
    }

    /// Embeddings `[n, EMBEDDING]` of features `[n, BUCKETS]`.
    pub fn forward(&self, features: Tensor<2>) -> Tensor<2> {
        self.fc2.forward(tanh(self.fc1.forward(features)))
    }

    /// Each phrase's embedding.
    pub fn embed(&self, phrases: &[&str], device: &Device) -> Result<Vec<Vec<f32>>, LearnError> {
        if phrases.is_empty() {
            return Ok(Vec::new());
        }
        let flat = to_vec(self.forward(feature_batch(phrases, device)))?;
        Ok(flat.chunks(EMBEDDING).map(<[f32]>::to_vec).collect())
    }
}

/// Settings of [`train`].
#[derive(Debug, Clone, PartialEq)]
pub struct PhraseTraining {
    /// Optimiser steps.
    pub steps: usize,
    /// Objects drawn per batch.
    pub objects_per_batch: usize,
    /// Phrases drawn per object (at most its count).
    pub phrases_per_object: usize,
    /// Adam's learning rate.
    pub learning_rate: f64,
    /// Seed of the initial weights and of the batches.
    pub seed: u64,
}

impl Default for PhraseTraining {
    fn default() -> Self {
        Self {
            steps: 300,
            objects_per_batch: 16,
            phrases_per_object: 4,
            learning_rate: 3e-3,
            seed: 1,
        }
    }
}

/// Trains the embedding on `objects` (each the phrases of one object; at least two objects
/// with two phrases) on `device` (an autodiff device). Returns the network and each step's
/// loss.
pub fn train(
    objects: &[Vec<String>],
    cfg: &PhraseTraining,
    device: &Device,
) -> Result<(PhraseEmbedding, Vec<f32>), LearnError> {
    let usable: Vec<&Vec<String>> = objects.iter().filter(|p| p.len() >= 2).collect();
    if usable.len() < 2 {
        return Err(FieldError::new("objects", "need two objects with two phrases or more").into());
    }
    if cfg.objects_per_batch < 2 || cfg.phrases_per_object < 2 {
        return Err(FieldError::new(
            "objects_per_batch",
            "need at least 2 objects and 2 phrases per object in a batch",
        )
        .into());
    }
    let mut net = crate::seeded_init::seeded(device, cfg.seed, PhraseEmbedding::new);
    let mut optim: ModuleOptimizer = AdamConfig::new().init();
    let mut rng = stream(cfg.seed, 0x9e37);
    let mut losses = Vec::with_capacity(cfg.steps);
    let mut order: Vec<usize> = (0..usable.len()).collect();
    for _ in 0..cfg.steps {
        order.shuffle(&mut rng);
        let mut phrases: Vec<&str> = Vec::new();
        let mut labels: Vec<usize> = Vec::new();
        for &o in order.iter().take(cfg.objects_per_batch) {
            let list = usable[o];
            let mut idx: Vec<usize> = (0..list.len()).collect();
            idx.shuffle(&mut rng);
            for &k in idx.iter().take(cfg.phrases_per_object) {
                phrases.push(&list[k]);
                labels.push(o);
            }
        }
        // Light word dropout: a phrase sometimes loses its first word, as references in
        // instructions are often shorter than the database's phrases.
        let dropped: Vec<String> = phrases
            .iter()
            .map(|p| {
                let words: Vec<&str> = p.split_whitespace().collect();
                if words.len() > 2 && rng.random_range(0.0..1.0) < 0.2 {
                    words[1..].join(" ")
                } else {
                    p.to_string()
                }
            })
            .collect();
        let refs: Vec<&str> = dropped.iter().map(String::as_str).collect();
        let Some(loss) = triplet_loss(net.forward(feature_batch(&refs, device)), &labels) else {
            continue;
        };
        losses.push(loss.clone().into_scalar::<f32>());
        let grads = GradientsParams::from_grads(loss.backward(), &net);
        net = optim.step(cfg.learning_rate, net, grads);
    }
    Ok((net, losses))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grounding::alignment::{KernelDensity, PHRASE_VARIANCE};
    use aviary_sim::object_database::builtin::{builtin_landmarks, database_phrases};
    use aviary_sim::world::novel_objects::{is_held_out, novel_objects};

    /// Trained on the built-in objects' phrases, the embedding tells the held-out objects
    /// apart by phrases it never saw: each held-out phrase, left out of its object's
    /// exemplars, is given by kernel density over the others to its object (a phrase with
    /// the colour) or to an object of its kind (without the colour, the two colourings of
    /// an archetype share it).
    #[test]
    fn held_out_phrases_find_their_object() -> Result<(), LearnError> {
        let device = Device::flex().autodiff();
        let train_objects: Vec<Vec<String>> = builtin_landmarks()
            .into_iter()
            .map(database_phrases)
            .collect();
        let (net, losses) = train(&train_objects, &PhraseTraining::default(), &device)?;
        let first = losses.iter().take(20).sum::<f32>() / 20.0;
        let last = losses.iter().rev().take(20).sum::<f32>() / 20.0;
        assert!(last < 0.7 * first, "loss {first:.3} -> {last:.3}");
        let held: Vec<(&str, Vec<String>)> = novel_objects()
            .iter()
            .filter(|d| is_held_out(d.name))
            .map(|d| (d.name, database_phrases(d)))
            .collect();
        let embedded: Vec<Vec<Vec<f32>>> = held
            .iter()
            .map(|(_, p)| net.embed(&p.iter().map(String::as_str).collect::<Vec<_>>(), &device))
            .collect::<Result<_, _>>()?;
        let split = |name: &str| {
            name.split_once('-')
                .map_or((String::new(), String::new()), |(c, a)| {
                    (c.to_string(), a.to_string())
                })
        };
        let (mut right, mut total) = (0, 0);
        for (o, phrases) in embedded.iter().enumerate() {
            let (colour, kind) = split(held[o].0);
            for (k, query) in phrases.iter().enumerate() {
                let exemplars: Vec<Vec<Vec<f32>>> = embedded
                    .iter()
                    .enumerate()
                    .map(|(m, p)| {
                        p.iter()
                            .enumerate()
                            .filter(|(j, _)| m != o || *j != k)
                            .map(|(_, e)| e.clone())
                            .collect()
                    })
                    .collect();
                let kde = KernelDensity::new(PHRASE_VARIANCE, exemplars)?;
                let p = kde.posterior(query);
                let Some(best) = (0..p.len()).max_by(|&a, &b| p[a].total_cmp(&p[b])) else {
                    continue;
                };
                let coloured = held[o].1[k].split_whitespace().any(|w| w == colour);
                let ok = if coloured {
                    best == o
                } else {
                    split(held[best].0).1 == kind
                };
                right += usize::from(ok);
                total += 1;
            }
        }
        let acc = right as f64 / total as f64;
        println!(
            "held-out phrase accuracy {acc:.3} ({right}/{total}), loss {first:.3} -> {last:.3}"
        );
        assert!(
            acc >= 0.8,
            "held-out phrase accuracy {acc:.2} ({right}/{total})"
        );
        Ok(())
    }
}
