//! Few-shot object grounding (REFERENCE.md A and A2): what a frame's region proposals and an
//! instruction's references have in common, through the object database.
//!
//! - [`alignment`]: kernel-density posteriors over the database's objects and drif's
//!   `Align(b, r)`.
//! - [`triplet`]: the triplet loss the crop and phrase embeddings are trained with.
//! - [`char_ngrams`]: the phrase embedding's input, defined for words never seen in
//!   training; [`phrase_embedding`]: the network over it, trained with the triplet loss.
//! - [`reference_spotting`]: object references in an instruction replaced by placeholders.
//! - [`region_proposals`]: an objectness segmenter's connected components as boxes and
//!   refined masks; [`crop_embedding`]: the network that embeds their crops.
//! - [`models`]: the three networks as one directory of checkpoints;
//!   [`grounder`]: references grounded in frames through an embedded database;
//!   [`training`]: `aviary train grounding`, with its evaluation on held-out objects;
//!   [`flights`]: grounding along rendered instruction flights, with the grounding map;
//!   [`evaluation`]: saved networks evaluated with an object database (frames and
//!   flights), as `grounding` jobs and `aviary eval grounding` run it;
//!   [`job_config`]: a `grounding` job's settings.
//! - [`placeholder_context`]: the bi-LSTM context vector of each placeholder and the
//!   context-grounding map, the few-shot PVN2's input.

pub mod alignment;
pub mod char_ngrams;
pub mod crop_embedding;
pub mod evaluation;
pub mod flights;
pub mod grounder;
pub mod job_config;
pub mod models;
pub mod phrase_embedding;
pub mod placeholder_context;
pub mod reference_spotting;
pub mod region_proposals;
pub mod training;
pub mod triplet;

// The front door: what the few-shot PVN2 (and any other task) uses of grounding.
pub use evaluation::{GroundingEvalConfig, GroundingEvaluation, evaluate_grounding};
pub use flights::SPOT_THRESHOLD;
pub use grounder::{EmbeddedDatabase, FrameGrounding, ground_frames};
pub use models::GroundingModels;
pub use placeholder_context::{
    CONTEXT as PLACEHOLDER_CONTEXT, PlaceholderContext, encode as encode_placeholders,
};
pub use reference_spotting::{ngram_affinity, spot};
pub use training::{GroundingTrainConfig, built_in_database, train_grounding};
