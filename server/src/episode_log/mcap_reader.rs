//! Reads an episode log back: its channels (topic, encoding, schema), message counts and
//! the summary, checking every record on the way (a truncated or foreign file is an error).

use std::collections::BTreeMap;
use std::path::Path;

use super::EpisodeLogError;

/// A channel of a log.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelInfo {
    /// Topic.
    pub topic: String,
    /// Message encoding (`protobuf`, `json`).
    pub message_encoding: String,
    /// Schema name (`foxglove.CompressedImage`, ...), empty for schemaless channels.
    pub schema: String,
    /// Messages on it.
    pub messages: u64,
}

/// What a log holds.
#[derive(Debug, Clone, PartialEq)]
pub struct McapContents {
    /// Channels by topic.
    pub channels: BTreeMap<String, ChannelInfo>,
    /// The `/summary` message, when there is one.
    pub summary: Option<serde_json::Value>,
    /// The first `/camera/image` PNG, when there is one.
    pub first_image_png: Option<Vec<u8>>,
}

/// Reads `path` as MCAP.
pub fn read_mcap(path: &Path) -> Result<McapContents, EpisodeLogError> {
    let bytes = std::fs::read(path).map_err(|source| EpisodeLogError::Io {
        path: path.display().to_string(),
        source,
    })?;
    read_bytes(&bytes)
}

/// Reads MCAP `bytes`.
pub fn read_bytes(bytes: &[u8]) -> Result<McapContents, EpisodeLogError> {
    let mut channels: BTreeMap<String, ChannelInfo> = BTreeMap::new();
    let mut summary = None;
    let mut first_image_png = None;
    for m in mcap::MessageStream::new(bytes)? {
        let m = m?;
        let c = channels
            .entry(m.channel.topic.clone())
            .or_insert_with(|| ChannelInfo {
                topic: m.channel.topic.clone(),
                message_encoding: m.channel.message_encoding.clone(),
                schema: m
                    .channel
                    .schema
                    .as_ref()
                    .map(|s| s.name.clone())
                    .unwrap_or_default(),
                messages: 0,
            });
        c.messages += 1;
        match m.channel.topic.as_str() {
            "/summary" => {
                summary = serde_json::from_slice(&m.data).ok();
            }
            "/camera/image" if first_image_png.is_none() => {
                use foxglove::Decode;
                let img = foxglove::schemas::CompressedImage::decode(&m.data[..]).map_err(|e| {
                    EpisodeLogError::Encode {
                        what: "/camera/image".into(),
                        message: e.to_string(),
                    }
                })?;
                first_image_png = Some(img.data.to_vec());
            }
            _ => {}
        }
    }
    Ok(McapContents {
        channels,
        summary,
        first_image_png,
    })
}
