//! Orchard datasets on disk: shards of samples in safetensors files plus a JSON index, so
//! recorded teacher data and DAgger aggregates survive restarts and open in Python.
//!
//! ```text
//! <dir>/
//!   dataset.json              {"version": 1, "width": 64, "height": 48,
//!                              "shards": [{"file", "samples", "bytes", "sha256", "source"}]}
//!   shard-00000.safetensors   rgb       u8  [n, height, width, 3]
//!                             mask      u8  [n, height, width]      1 = fruit pixel
//!                             waypoints f32 [n, 3, 6]               +0.5/+1.0/+1.5 s pose
//!                                                                   increments (x, y, z m;
//!                                                                   yaw, pitch, roll rad)
//!                             seen      u8  [n]                     teacher had seen the fruit
//!                             seed      u64 [n]                     episode seed
//! ```
//! Shards are written to a temporary name and renamed, then the index is rewritten the same
//! way, so a crash leaves either the old or the new dataset, never a half-written one.
//! Mirror augmentation is applied when training, not stored.

use std::path::{Path, PathBuf};

use safetensors::{Dtype, SafeTensors, tensor::TensorView};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::LearnError;
use crate::bins::{AXES, WAYPOINTS};

use super::sample::Sample;
use crate::tensors::ImageSize;

/// Format version of `dataset.json`.
pub const DATASET_VERSION: u32 = 1;

/// One shard in the index.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ShardEntry {
    /// File name inside the dataset directory.
    pub file: String,
    /// Samples in the shard.
    pub samples: usize,
    /// File size, bytes.
    pub bytes: u64,
    /// Lower-case hex SHA-256 of the file.
    pub sha256: String,
    /// Where the samples come from (`teacher`, `dagger-<round>`).
    pub source: String,
    /// Episodes flown for the shard.
    #[serde(default)]
    pub episodes: usize,
    /// Of those, episodes that reached the pre-grasp pose.
    #[serde(default)]
    pub successes: usize,
}

/// `dataset.json`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct DatasetIndex {
    /// [`DATASET_VERSION`].
    pub version: u32,
    /// Image width, pixels.
    pub width: usize,
    /// Image height, pixels.
    pub height: usize,
    /// The shards, in the order they were written.
    pub shards: Vec<ShardEntry>,
}

impl DatasetIndex {
    /// Samples over all shards.
    pub fn samples(&self) -> usize {
        self.shards.iter().map(|s| s.samples).sum()
    }
}

/// A dataset directory.
#[derive(Debug, Clone)]
pub struct Dataset {
    dir: PathBuf,
    index: DatasetIndex,
}

fn io(path: &Path, e: impl std::fmt::Display) -> LearnError {
    LearnError::Data {
        path: path.display().to_string(),
        problem: e.to_string(),
    }
}

fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), LearnError> {
    let tmp = path.with_extension(format!("tmp-{}", std::process::id()));
    std::fs::write(&tmp, bytes).map_err(|e| io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| io(path, e))
}

fn hex_sha256(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

impl Dataset {
    /// Opens the dataset in `dir`, or creates an empty one of image size `size` there.
    pub fn open_or_create(dir: &Path, size: ImageSize) -> Result<Self, LearnError> {
        if dir.join("dataset.json").exists() {
            let d = Self::open(dir)?;
            if d.index.width != size.width || d.index.height != size.height {
                return Err(io(
                    dir,
                    format!(
                        "holds {}x{} images, the config asks for {}x{}",
                        d.index.width, d.index.height, size.width, size.height
                    ),
                ));
            }
            return Ok(d);
        }
        std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
        let d = Self {
            dir: dir.to_path_buf(),
            index: DatasetIndex {
                version: DATASET_VERSION,
                width: size.width,
                height: size.height,
                shards: Vec::new(),
            },
        };
        d.write_index()?;
        Ok(d)
    }

    /// Opens an existing dataset, checking the index (not yet the shards' checksums: those
    /// are checked as each shard is read).
    pub fn open(dir: &Path) -> Result<Self, LearnError> {
        let p = dir.join("dataset.json");
        let text = std::fs::read_to_string(&p).map_err(|e| io(&p, e))?;
        let index: DatasetIndex =
            serde_json::from_str(&text).map_err(|e| io(&p, format!("not a dataset index: {e}")))?;
        if index.version != DATASET_VERSION {
            return Err(io(
                &p,
                format!(
                    "version {} is not supported (this build reads {DATASET_VERSION})",
                    index.version
                ),
            ));
        }
        Ok(Self {
            dir: dir.to_path_buf(),
            index,
        })
    }

    /// The index.
    pub fn index(&self) -> &DatasetIndex {
        &self.index
    }

    /// Image size of the samples.
    pub fn size(&self) -> ImageSize {
        ImageSize {
            width: self.index.width,
            height: self.index.height,
        }
    }

    fn write_index(&self) -> Result<(), LearnError> {
        let json = serde_json::to_string_pretty(&self.index).map_err(|e| io(&self.dir, e))?;
        write_atomic(&self.dir.join("dataset.json"), json.as_bytes())
    }

    /// Appends a shard of `samples` from `source`, flown in `episodes` episodes of which
    /// `successes` succeeded (an empty shard still records the episodes).
    pub fn append(
        &mut self,
        samples: &[Sample],
        source: &str,
        episodes: usize,
        successes: usize,
    ) -> Result<(), LearnError> {
        let size = self.size();
        let bytes = encode_shard(samples, size).map_err(|e| io(&self.dir, e))?;
        let file = format!("shard-{:05}.safetensors", self.index.shards.len());
        write_atomic(&self.dir.join(&file), &bytes)?;
        self.index.shards.push(ShardEntry {
            file,
            samples: samples.len(),
            bytes: bytes.len() as u64,
            sha256: hex_sha256(&bytes),
            source: source.to_string(),
            episodes,
            successes,
        });
        self.write_index()
    }

    /// Reads shard `i`, verifying its size and checksum.
    pub fn read_shard(&self, i: usize) -> Result<Vec<Sample>, LearnError> {
        let entry = self
            .index
            .shards
            .get(i)
            .ok_or_else(|| io(&self.dir, format!("has no shard {i}")))?;
        let p = self.dir.join(&entry.file);
        let bytes = std::fs::read(&p).map_err(|e| io(&p, e))?;
        if bytes.len() as u64 != entry.bytes || hex_sha256(&bytes) != entry.sha256 {
            return Err(io(
                &p,
                "size or checksum differs from dataset.json (corrupt)",
            ));
        }
        decode_shard(&bytes, self.size()).map_err(|e| io(&p, e))
    }

    /// Every sample, shard by shard.
    pub fn load_all(&self) -> Result<Vec<Sample>, LearnError> {
        let mut out = Vec::with_capacity(self.index.samples());
        for i in 0..self.index.shards.len() {
            out.extend(self.read_shard(i)?);
        }
        Ok(out)
    }
}

/// Samples as the bytes of one shard file (also how rollout workers ship samples).
pub fn encode_shard(samples: &[Sample], size: ImageSize) -> Result<Vec<u8>, String> {
    let n = samples.len();
    let (w, h) = (size.width, size.height);
    let mut rgb = Vec::with_capacity(n * w * h * 3);
    let mut mask = Vec::with_capacity(n * w * h);
    let mut wps = Vec::with_capacity(n * WAYPOINTS * AXES * 4);
    let mut seen = Vec::with_capacity(n);
    let mut seed = Vec::with_capacity(n * 8);
    for s in samples {
        if s.rgb.len() != w * h * 3 || s.mask.len() != w * h {
            return Err(format!("a sample is not {w}x{h}"));
        }
        rgb.extend_from_slice(&s.rgb);
        mask.extend_from_slice(&s.mask);
        for v in s.waypoints.iter().flatten() {
            wps.extend_from_slice(&v.to_le_bytes());
        }
        seen.push(u8::from(s.seen));
        seed.extend_from_slice(&s.seed.to_le_bytes());
    }
    fn view(dtype: Dtype, shape: Vec<usize>, data: &[u8]) -> Result<TensorView<'_>, String> {
        TensorView::new(dtype, shape, data).map_err(|e| e.to_string())
    }
    let tensors = vec![
        ("mask", view(Dtype::U8, vec![n, h, w], &mask)?),
        ("rgb", view(Dtype::U8, vec![n, h, w, 3], &rgb)?),
        ("seed", view(Dtype::U64, vec![n], &seed)?),
        ("seen", view(Dtype::U8, vec![n], &seen)?),
        (
            "waypoints",
            view(Dtype::F32, vec![n, WAYPOINTS, AXES], &wps)?,
        ),
    ];
    safetensors::serialize(tensors, None).map_err(|e| e.to_string())
}

/// Samples from the bytes of one shard file.
pub fn decode_shard(bytes: &[u8], size: ImageSize) -> Result<Vec<Sample>, String> {
    let st = SafeTensors::deserialize(bytes).map_err(|e| format!("not safetensors: {e}"))?;
    let get = |name: &str, dtype: Dtype| -> Result<(Vec<usize>, &[u8]), String> {
        let t = st.tensor(name).map_err(|e| format!("tensor {name}: {e}"))?;
        if t.dtype() != dtype {
            return Err(format!(
                "tensor {name} is {:?}, expected {dtype:?}",
                t.dtype()
            ));
        }
        Ok((t.shape().to_vec(), t.data()))
    };
    let (w, h) = (size.width, size.height);
    let (rs, rgb) = get("rgb", Dtype::U8)?;
    let n = rs.first().copied().unwrap_or(0);
    let expect = |name: &str, got: &[usize], want: &[usize]| {
        if got == want {
            Ok(())
        } else {
            Err(format!(
                "tensor {name} has shape {got:?}, expected {want:?}"
            ))
        }
    };
    expect("rgb", &rs, &[n, h, w, 3])?;
    let (ms, mask) = get("mask", Dtype::U8)?;
    expect("mask", &ms, &[n, h, w])?;
    let (ws, wps) = get("waypoints", Dtype::F32)?;
    expect("waypoints", &ws, &[n, WAYPOINTS, AXES])?;
    let (ss, seen) = get("seen", Dtype::U8)?;
    expect("seen", &ss, &[n])?;
    let (ds, seed) = get("seed", Dtype::U64)?;
    expect("seed", &ds, &[n])?;
    let px = w * h;
    let per = WAYPOINTS * AXES;
    Ok((0..n)
        .map(|i| {
            let mut waypoints = [[0.0f32; AXES]; WAYPOINTS];
            for (k, v) in waypoints.iter_mut().flatten().enumerate() {
                let o = 4 * (i * per + k);
                *v = f32::from_le_bytes([wps[o], wps[o + 1], wps[o + 2], wps[o + 3]]);
            }
            let mut sb = [0u8; 8];
            sb.copy_from_slice(&seed[8 * i..8 * i + 8]);
            Sample {
                rgb: rgb[3 * px * i..3 * px * (i + 1)].to_vec(),
                mask: mask[px * i..px * (i + 1)].to_vec(),
                waypoints,
                seen: seen[i] != 0,
                seed: u64::from_le_bytes(sb),
            }
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("aviary-dataset-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    fn samples(n: usize, size: ImageSize) -> Vec<Sample> {
        (0..n)
            .map(|i| Sample {
                rgb: (0..size.pixels() * 3).map(|k| (k * 7 + i) as u8).collect(),
                mask: (0..size.pixels())
                    .map(|k| u8::from(k % 5 == i % 5))
                    .collect(),
                waypoints: [[i as f32 * 0.1, -0.2, 0.3, 0.01, -0.02, 0.03]; WAYPOINTS],
                seen: i % 2 == 0,
                seed: 1000 + i as u64,
            })
            .collect()
    }

    #[test]
    fn shards_round_trip_and_reopen() {
        let size = ImageSize {
            width: 8,
            height: 4,
        };
        let dir = tmp("roundtrip");
        let mut d = Dataset::open_or_create(&dir, size).unwrap();
        let a = samples(5, size);
        let b = samples(3, size);
        d.append(&a, "teacher", 2, 1).unwrap();
        d.append(&b, "dagger-1", 1, 0).unwrap();
        let d2 = Dataset::open_or_create(&dir, size).unwrap();
        assert_eq!(d2.index().samples(), 8);
        let all = d2.load_all().unwrap();
        assert_eq!(&all[..5], &a[..]);
        assert_eq!(&all[5..], &b[..]);
        let other = ImageSize {
            width: 16,
            height: 4,
        };
        let e = Dataset::open_or_create(&dir, other)
            .unwrap_err()
            .to_string();
        assert!(e.contains("8x4"), "{e}");
    }

    #[test]
    fn a_corrupt_shard_is_refused_by_name() {
        let size = ImageSize {
            width: 8,
            height: 4,
        };
        let dir = tmp("corrupt");
        let mut d = Dataset::open_or_create(&dir, size).unwrap();
        d.append(&samples(2, size), "teacher", 1, 1).unwrap();
        let p = dir.join("shard-00000.safetensors");
        let mut bytes = std::fs::read(&p).unwrap();
        let last = bytes.len() - 1;
        bytes[last] ^= 0xff;
        std::fs::write(&p, bytes).unwrap();
        let e = d.read_shard(0).unwrap_err().to_string();
        assert!(e.contains("shard-00000") && e.contains("corrupt"), "{e}");
    }
}
