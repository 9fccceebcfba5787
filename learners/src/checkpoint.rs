//! Checkpoints: a directory per checkpoint, written atomically (temporary directory, then
//! rename), so a crash never leaves a half-written checkpoint under the final name.
//!
//! ```text
//! <name>/
//!   config.json          version, architecture and its config, bin ranges, training step,
//!                        user metadata, and the size and SHA-256 of every file below
//!   model.safetensors    the weights (and batch-norm statistics), named by module path,
//!                        e.g. `stem.weight`, `block1.bn1.running_mean`, `head.bias`
//!   model.bpk            the same weights in burn's burnpack format with parameter ids
//!                        (resuming needs the ids to match the optimizer state)
//!   optimizer.bpk        optimizer state (present when saved for resuming)
//! ```
//!
//! `model.safetensors` loads in Python with `safetensors.numpy.load_file` (or torch); the
//! tensor layouts are PyTorch's (`[out, in, kh, kw]` convolutions, `[out, in]` linear layers
//! stored as burn's `[in, out]`; see [`tensor_names`]).

use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::optim::{AdamConfig, ModuleOptimizer, OptimizerRecord};
use burn::store::{BurnpackStore, ModuleSnapshot, SafetensorsStore};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::LearnError;
use crate::bins::BinRanges;
use crate::resnet8::ResNet8Config;
use crate::unet::UNetConfig;

/// Format version written to every `config.json`; loading refuses other versions.
pub const CHECKPOINT_VERSION: u32 = 1;

/// Which network a checkpoint holds: its name (`config.json`'s `model.architecture`) and its
/// configuration (the other fields of `model`). Open to any network: a network's config type
/// names itself through [`NetworkConfig`]; a network of fixed sizes has a name only
/// ([`Architecture::fixed`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Architecture {
    name: String,
    config: serde_json::Map<String, serde_json::Value>,
}

/// A network configuration that a checkpoint can record.
pub trait NetworkConfig: Serialize + serde::de::DeserializeOwned + PartialEq {
    /// The `architecture` name checkpoints of this network carry (kebab-case).
    const ARCHITECTURE: &'static str;
}

impl NetworkConfig for ResNet8Config {
    const ARCHITECTURE: &'static str = "resnet8";
}

impl NetworkConfig for UNetConfig {
    const ARCHITECTURE: &'static str = "unet";
}

impl Architecture {
    /// The architecture of a network configured by `cfg`.
    pub fn of<C: NetworkConfig>(cfg: &C) -> Result<Self, LearnError> {
        let config = match serde_json::to_value(cfg) {
            Ok(serde_json::Value::Object(m)) => m,
            Ok(other) => {
                return Err(LearnError::Invalid(aviary_proto::FieldError::new(
                    "model",
                    format!("a network config must be an object, not {other}"),
                )));
            }
            Err(e) => {
                return Err(LearnError::Invalid(aviary_proto::FieldError::new(
                    "model",
                    e.to_string(),
                )));
            }
        };
        Ok(Self {
            name: C::ARCHITECTURE.to_string(),
            config,
        })
    }

    /// The architecture of a network of fixed sizes called `name`.
    pub fn fixed(name: &str) -> Self {
        Self {
            name: name.to_string(),
            config: serde_json::Map::new(),
        }
    }

    /// The architecture's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The configuration as `C`, or `None` when the checkpoint holds another network (or a
    /// configuration `C` cannot read). Fields a newer `C` added take their defaults.
    pub fn config<C: NetworkConfig>(&self) -> Option<C> {
        if self.name != C::ARCHITECTURE {
            return None;
        }
        serde_json::from_value(serde_json::Value::Object(self.config.clone())).ok()
    }

    /// Whether this is the network `cfg` configures.
    pub fn is<C: NetworkConfig>(&self, cfg: &C) -> bool {
        self.config::<C>().as_ref() == Some(cfg)
    }
}

impl Serialize for Architecture {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut map = serializer.serialize_map(Some(self.config.len() + 1))?;
        map.serialize_entry("architecture", &self.name)?;
        for (k, v) in &self.config {
            map.serialize_entry(k, v)?;
        }
        map.end()
    }
}

impl<'de> Deserialize<'de> for Architecture {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let mut config = serde_json::Map::<String, serde_json::Value>::deserialize(deserializer)?;
        let name = match config.remove("architecture") {
            Some(serde_json::Value::String(name)) => name,
            Some(other) => {
                return Err(serde::de::Error::custom(format!(
                    "`architecture` must be a string, not {other}"
                )));
            }
            None => return Err(serde::de::Error::missing_field("architecture")),
        };
        Ok(Self { name, config })
    }
}

/// A file of a checkpoint and its checksum.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FileEntry {
    /// File name inside the checkpoint directory.
    pub name: String,
    /// Size, bytes.
    pub bytes: u64,
    /// Lower-case hex SHA-256.
    pub sha256: String,
}

/// `config.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointConfig {
    /// [`CHECKPOINT_VERSION`].
    pub version: u32,
    /// Network and configuration.
    pub model: Architecture,
    /// Bin ranges of the classifier's outputs (ResNet8).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bins: Option<BinRanges>,
    /// Optimizer steps taken when saved.
    pub step: u64,
    /// Free-form training metadata (losses, dataset, seed...).
    #[serde(default)]
    pub metadata: serde_json::Value,
    /// The files and their checksums (filled in when saving).
    #[serde(default)]
    pub files: Vec<FileEntry>,
}

impl CheckpointConfig {
    /// A config for `model` at `step`.
    pub fn new(model: Architecture, step: u64) -> Self {
        Self {
            version: CHECKPOINT_VERSION,
            model,
            bins: None,
            step,
            metadata: serde_json::Value::Null,
            files: Vec::new(),
        }
    }
}

fn err(path: &Path, problem: impl Into<String>) -> LearnError {
    LearnError::Checkpoint {
        path: path.display().to_string(),
        problem: problem.into(),
    }
}

/// Size in bytes and lowercase hex SHA-256 of the file at `path`.
pub fn sha256_file(path: &Path) -> Result<(u64, String), LearnError> {
    let bytes = std::fs::read(path).map_err(|e| err(path, e.to_string()))?;
    let digest = Sha256::digest(&bytes);
    Ok((
        bytes.len() as u64,
        digest.iter().map(|b| format!("{b:02x}")).collect(),
    ))
}

/// Saves `model` (and optionally the optimizer state bytes from
/// `OptimizerRecord::into_bytes`) as checkpoint directory `dir`, replacing nothing until
/// everything is written.
pub fn save<M: Module + ModuleSnapshot>(
    dir: &Path,
    config: &CheckpointConfig,
    model: &M,
    optimizer: Option<Vec<u8>>,
) -> Result<(), LearnError> {
    let parent = dir
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).map_err(|e| err(parent, e.to_string()))?;
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "checkpoint".into());
    let tmp = parent.join(format!(".{name}.tmp-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(|e| err(&tmp, e.to_string()))?;

    let mut st = SafetensorsStore::from_file(tmp.join("model.safetensors"))
        .metadata("aviary_checkpoint_version", CHECKPOINT_VERSION.to_string());
    model
        .save_into(&mut st)
        .map_err(|e| err(&tmp, format!("writing model.safetensors: {e}")))?;
    let mut bp = BurnpackStore::from_file(tmp.join("model.bpk"));
    model
        .save_into(&mut bp)
        .map_err(|e| err(&tmp, format!("writing model.bpk: {e}")))?;
    let mut names = vec!["model.safetensors", "model.bpk"];
    if let Some(bytes) = optimizer {
        std::fs::write(tmp.join("optimizer.bpk"), bytes).map_err(|e| err(&tmp, e.to_string()))?;
        names.push("optimizer.bpk");
    }
    let mut cfg = config.clone();
    cfg.version = CHECKPOINT_VERSION;
    cfg.files = names
        .iter()
        .map(|n| {
            sha256_file(&tmp.join(n)).map(|(bytes, sha256)| FileEntry {
                name: n.to_string(),
                bytes,
                sha256,
            })
        })
        .collect::<Result<_, _>>()?;
    let json = serde_json::to_string_pretty(&cfg).map_err(|e| err(&tmp, e.to_string()))?;
    std::fs::write(tmp.join("config.json"), json).map_err(|e| err(&tmp, e.to_string()))?;
    if dir.exists() {
        // Move the old checkpoint aside first so a crash leaves one complete version.
        let old = parent.join(format!(".{name}.old-{}", std::process::id()));
        std::fs::rename(dir, &old).map_err(|e| err(dir, e.to_string()))?;
        std::fs::rename(&tmp, dir).map_err(|e| err(dir, e.to_string()))?;
        let _ = std::fs::remove_dir_all(&old);
    } else {
        std::fs::rename(&tmp, dir).map_err(|e| err(dir, e.to_string()))?;
    }
    Ok(())
}

/// Reads and verifies `config.json` and the checksums of the files it lists.
pub fn load_config(dir: &Path) -> Result<CheckpointConfig, LearnError> {
    let path = dir.join("config.json");
    let text = std::fs::read_to_string(&path).map_err(|e| err(&path, e.to_string()))?;
    let cfg: CheckpointConfig = serde_json::from_str(&text)
        .map_err(|e| err(&path, format!("not a checkpoint config: {e}")))?;
    if cfg.version != CHECKPOINT_VERSION {
        return Err(err(
            &path,
            format!(
                "version {} is not supported (this build reads version {CHECKPOINT_VERSION})",
                cfg.version
            ),
        ));
    }
    for f in &cfg.files {
        let p = dir.join(&f.name);
        let (bytes, sha) = sha256_file(&p)?;
        if bytes != f.bytes {
            return Err(err(
                &p,
                format!(
                    "is {bytes} bytes, expected {} (truncated or replaced)",
                    f.bytes
                ),
            ));
        }
        if sha != f.sha256 {
            return Err(err(&p, "checksum mismatch (corrupt or replaced)"));
        }
    }
    Ok(cfg)
}

fn check_applied(path: &Path, result: burn::store::ApplyResult) -> Result<(), LearnError> {
    if !result.errors.is_empty() {
        return Err(err(
            path,
            format!("tensors do not fit the model: {:?}", result.errors),
        ));
    }
    if !result.missing.is_empty() {
        let names: Vec<&str> = result.missing.iter().map(|(n, _)| n.as_str()).collect();
        return Err(err(
            path,
            format!("missing tensors {names:?} (another architecture?)"),
        ));
    }
    if !result.unused.is_empty() {
        return Err(err(
            path,
            format!(
                "unexpected tensors {:?} (another architecture?)",
                result.unused
            ),
        ));
    }
    Ok(())
}

/// Loads the weights of checkpoint `dir` into `model` (built from the checkpoint's config).
/// `with_ids` loads the burnpack copy, keeping parameter ids (to resume an optimizer).
pub fn load_weights<M: Module + ModuleSnapshot>(
    dir: &Path,
    mut model: M,
    with_ids: bool,
) -> Result<M, LearnError> {
    let result = if with_ids {
        let p = dir.join("model.bpk");
        let mut store = BurnpackStore::from_file(&p);
        model.load_from(&mut store).map_err(|e| {
            err(
                &p,
                format!("does not fit the model (another architecture?): {e}"),
            )
        })?
    } else {
        let p = dir.join("model.safetensors");
        let mut store = SafetensorsStore::from_file(&p);
        model.load_from(&mut store).map_err(|e| {
            err(
                &p,
                format!("does not fit the model (another architecture?): {e}"),
            )
        })?
    };
    check_applied(dir, result)?;
    Ok(model)
}

/// The optimizer state bytes of checkpoint `dir`, if it has any.
pub fn load_optimizer(dir: &Path) -> Result<Option<Vec<u8>>, LearnError> {
    let p = dir.join("optimizer.bpk");
    if !p.exists() {
        return Ok(None);
    }
    std::fs::read(&p)
        .map(Some)
        .map_err(|e| err(&p, e.to_string()))
}

/// The state of `optim` as bytes for [`save`] (`dir` names the checkpoint in errors).
pub fn optimizer_bytes(optim: &ModuleOptimizer, dir: &Path) -> Result<Vec<u8>, LearnError> {
    optim
        .to_record()
        .into_bytes()
        .map(|b| b.to_vec())
        .map_err(|e| err(dir, format!("optimizer state: {e:?}")))
}

/// An Adam optimizer with the state saved in checkpoint `dir` (a fresh one when it has
/// none).
pub fn load_adam(dir: &Path) -> Result<ModuleOptimizer, LearnError> {
    let Some(bytes) = load_optimizer(dir)? else {
        return Ok(AdamConfig::new().init());
    };
    let record = OptimizerRecord::from_bytes(burn::tensor::Bytes::from_bytes_vec(bytes))
        .map_err(|e| err(dir, format!("optimizer state: {e:?}")))?;
    Ok(AdamConfig::new().init().load_record(record))
}

/// Names and shapes of a module's stored tensors (what `model.safetensors` contains).
pub fn tensor_names<M: Module + ModuleSnapshot>(model: &M) -> Vec<(String, Vec<usize>)> {
    model
        .collect(None, None, false)
        .into_iter()
        .map(|t| (t.name.clone(), t.shape.to_vec()))
        .collect()
}

/// Trainable parameters of a module (stored tensors other than batch-norm running statistics).
pub fn trainable_parameters<M: Module + ModuleSnapshot>(model: &M) -> usize {
    model
        .collect(None, None, false)
        .into_iter()
        .filter(|t| !t.name.ends_with("running_mean") && !t.name.ends_with("running_var"))
        .map(|t| t.shape.iter().product::<usize>())
        .sum()
}

/// The checkpoint directory name of a step (`step-00001200`), sortable.
pub fn step_name(step: u64) -> String {
    format!("step-{step:08}")
}

/// The newest complete checkpoint under `root` (by step in the name), if any.
pub fn latest(root: &Path) -> Option<PathBuf> {
    let mut best: Option<(u64, PathBuf)> = None;
    for e in std::fs::read_dir(root).ok()?.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if let Some(step) = name
            .strip_prefix("step-")
            .and_then(|s| s.parse::<u64>().ok())
            && e.path().join("config.json").exists()
            && best.as_ref().is_none_or(|(b, _)| step > *b)
        {
            best = Some((step, e.path()));
        }
    }
    best.map(|(_, p)| p)
}
