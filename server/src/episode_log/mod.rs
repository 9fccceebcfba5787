//! Episode logs as MCAP files that open in Foxglove and Rerun.
//!
//! An episode is flown once and recorded as an [`EpisodeRecord`](aviary_proto::EpisodeRecord)
//! (poses, actions, objects); its first-person frames are re-rendered from the recorded poses
//! ([`frames`]) with the same seeded scene randomisation the policy saw, then everything is
//! written by [`mcap_writer`] with the `foxglove` crate's Protobuf schemas. [`mcap_reader`]
//! reads a log back (channels, message counts, images) for tests and tools.
//!
//! Topics (times are sim time since the episode start, written as nanoseconds):
//!
//! | topic | encoding | schema | what |
//! |---|---|---|---|
//! | `/camera/image` | protobuf | `foxglove.CompressedImage` (PNG) | first-person RGB |
//! | `/camera/mask` | protobuf | `foxglove.CompressedImage` (PNG) | per-pixel class colours (segmentation) |
//! | `/camera/calibration` | protobuf | `foxglove.CameraCalibration` | pinhole intrinsics, frame `camera` |
//! | `/tf` | protobuf | `foxglove.FrameTransform` | `world -> base_link` per sample, `base_link -> camera` once |
//! | `/drone/pose` | protobuf | `foxglove.PoseInFrame` | body pose in `world` |
//! | `/world` | protobuf | `foxglove.SceneUpdate` | the world's objects (and the ground-truth path) |
//! | `/actions` | json | - | each action with its sim time |
//! | `/instruction` | json | - | `{"text": ...}` once (language tasks) |
//! | `/summary` | json | - | the episode summary, at the end |
//! | `/pvn/visitation` | protobuf | `foxglove.Grid` (RGBA) | PVN2 episodes: the predicted trajectory-visitation distribution on the global map, each action step, in `world` |
//! | `/pvn/goal` | protobuf | `foxglove.Grid` (RGBA) | PVN2 episodes: the predicted goal distribution, likewise |
//! | `/grounding/masks` | protobuf | `foxglove.CompressedImage` (PNG) | grounding episodes: the camera image dimmed, each reference's mask over it in its colour, each step |
//! | `/grounding/map` | protobuf | `foxglove.Grid` (RGBA) | grounding episodes: the references' masks projected on the ground and accumulated by element-wise max, each step, in `world` |
//! | `/grounding/references` | json | - | grounding episodes: per step, the proposals (box, objectness, most likely object) and per reference its text, named object, best proposal and alignments |
//!
//! Frames: `world` is ENU (x east, y north, z up), `base_link` is the body's FLU frame, and
//! `camera` is the optical frame Foxglove expects (x right, y down, z forward).

pub mod frames;
pub mod json_series;
pub mod map_layers;
pub mod mcap_reader;
pub mod mcap_writer;

pub use frames::{LoggedFrame, render_frames};
pub use json_series::{ImageSeries, JsonSeries, LogExtras};
pub use map_layers::MapLayer;
pub use mcap_reader::{McapContents, read_mcap};
pub use mcap_writer::{write_mcap, write_mcap_with_extras, write_mcap_with_layers};

/// The name of the world frame (ENU) every logged pose and map layer is in.
pub const WORLD_FRAME: &str = "world";

/// Errors of episode logging.
#[derive(Debug, thiserror::Error)]
pub enum EpisodeLogError {
    /// A file could not be written or read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// What went wrong.
        source: std::io::Error,
    },
    /// The MCAP library refused the data (or the file is not valid MCAP).
    #[error("mcap: {0}")]
    Mcap(String),
    /// Encoding a message or an image failed.
    #[error("encoding {what}: {message}")]
    Encode {
        /// What was being encoded.
        what: String,
        /// The encoder's message.
        message: String,
    },
    /// Rebuilding the episode's world failed.
    #[error(transparent)]
    Sim(#[from] aviary_sim::SimError),
    /// Rendering failed.
    #[error(transparent)]
    Render(#[from] aviary_sim::render::RenderError),
}

impl From<mcap::McapError> for EpisodeLogError {
    fn from(e: mcap::McapError) -> Self {
        Self::Mcap(e.to_string())
    }
}
