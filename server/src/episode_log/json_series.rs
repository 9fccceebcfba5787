//! Time series an episode log carries besides the episode itself: JSON messages (SuReAL's
//! per-step rewards and value estimates) and images (few-shot grounding's masks).

/// One JSON channel: a message per step.
#[derive(Debug, Clone, PartialEq)]
pub struct JsonSeries {
    /// The MCAP topic (e.g. `/rl/reward`).
    pub topic: &'static str,
    /// `(sim time s, message)` per step.
    pub frames: Vec<(f64, serde_json::Value)>,
}

/// One image channel (`foxglove.CompressedImage`, PNG) in the camera's frame: a picture per
/// step, e.g. few-shot grounding's per-reference masks over the camera image.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageSeries {
    /// The MCAP topic (e.g. `/grounding/masks`).
    pub topic: &'static str,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// `(sim time s, RGB8 row-major)` per step.
    pub frames: Vec<(f64, Vec<u8>)>,
}

/// What a job adds to an episode log: map layers (`foxglove.Grid`), JSON series and image
/// series.
#[derive(Debug, Clone, Default)]
pub struct LogExtras {
    /// Map layers over the world.
    pub layers: Vec<super::MapLayer>,
    /// JSON channels.
    pub series: Vec<JsonSeries>,
    /// Image channels.
    pub images: Vec<ImageSeries>,
}
