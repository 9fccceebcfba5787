//! Time series of JSON messages an episode log carries besides the episode itself (SuReAL's
//! per-step rewards and value estimates).

/// One JSON channel: a message per step.
#[derive(Debug, Clone, PartialEq)]
pub struct JsonSeries {
    /// The MCAP topic (e.g. `/rl/reward`).
    pub topic: &'static str,
    /// `(sim time s, message)` per step.
    pub frames: Vec<(f64, serde_json::Value)>,
}

/// What a job adds to an episode log: map layers (`foxglove.Grid`) and JSON series.
#[derive(Debug, Clone, Default)]
pub struct LogExtras {
    /// Map layers over the world.
    pub layers: Vec<super::MapLayer>,
    /// JSON channels.
    pub series: Vec<JsonSeries>,
}
