//! Few-shot object grounding (REFERENCE.md A and A2): what a frame's region proposals and an
//! instruction's references have in common, through the object database.
//!
//! - [`alignment`]: kernel-density posteriors over the database's objects and drif's
//!   `Align(b, r)`.
//! - [`triplet`]: the triplet loss the crop and phrase embeddings are trained with.
//! - [`char_ngrams`]: the phrase embedding's input, defined for words never seen in
//!   training; [`phrase_embedding`]: the network over it, trained with the triplet loss.
//! - [`reference_spotting`]: object references in an instruction replaced by placeholders.

pub mod alignment;
pub mod char_ngrams;
pub mod phrase_embedding;
pub mod reference_spotting;
pub mod triplet;
