//! Starting a PVN2 run from another run's supervised stages: its oracle flights and its Stage
//! 1 checkpoint (weights and optimiser state), so a SuReAL run (or a longer supervised one)
//! continues where a finished `pvn2-supervised` run stopped instead of training Stage 1
//! again. Stage 2's behaviour cloning is cheap and deterministic by seed, so it is trained
//! again in the new run from its own config.
//!
//! The flights are hard-linked (they are written once through a rename and never changed);
//! the Stage 1 checkpoint is copied. `start.json` in the new run records the source and is
//! written last, so an interrupted seeding is simply done again.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::LearnError;
use crate::checkpoint;
use crate::pipeline::{RunDir, StepCheckpoints, write_atomic};

use super::config::Pvn2TrainConfig;

/// The file in a run directory that records where the run started from.
pub const START_FILE: &str = "start.json";

/// What a run started from.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct StartRecord {
    /// The source run directory, as given.
    pub from: String,
    /// The Stage 1 step of the checkpoint taken over.
    pub stage1_step: u64,
}

fn invalid(problem: impl Into<String>) -> LearnError {
    LearnError::Invalid(aviary_proto::FieldError::new("start_from", problem))
}

fn io(path: &Path, e: impl std::fmt::Display) -> LearnError {
    LearnError::Data {
        path: path.display().to_string(),
        problem: e.to_string(),
    }
}

/// The first leaf path (`a.b.c`) where two JSON values differ.
fn first_difference(a: &serde_json::Value, b: &serde_json::Value, at: &str) -> Option<String> {
    use serde_json::Value;
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let mut keys: Vec<&String> = x.keys().chain(y.keys()).collect();
            keys.sort();
            keys.dedup();
            keys.into_iter().find_map(|k| {
                let path = if at.is_empty() {
                    k.clone()
                } else {
                    format!("{at}.{k}")
                };
                match (x.get(k), y.get(k)) {
                    (Some(p), Some(q)) => first_difference(p, q, &path),
                    _ => Some(path),
                }
            })
        }
        _ if a == b => None,
        _ => Some(at.to_string()),
    }
}

/// Checks that `cfg` can continue from a run of `start`: the same seed, world, vision,
/// oracle data and Stage 1 networks, and Stage 1 training that differs at most in its step
/// count and bookkeeping (checkpoint, validation and keeping intervals). Stage 2, the policy,
/// the evaluation and the method are the new run's own.
pub fn check_compatible(start: &Pvn2TrainConfig, cfg: &Pvn2TrainConfig) -> Result<(), LearnError> {
    let shared = |c: &Pvn2TrainConfig| -> Result<serde_json::Value, LearnError> {
        let mut training = c.stage1_training.clone();
        training.steps = 0;
        training.checkpoint_every = 1;
        training.validate_every = 0;
        training.keep_every = 0;
        serde_json::to_value(serde_json::json!({
            "seed": c.seed,
            "world": c.world,
            "vision": c.vision,
            "data": c.data,
            "stage1": c.stage1,
            "stage1_training": training,
        }))
        .map_err(|e| invalid(e.to_string()))
    };
    match first_difference(&shared(start)?, &shared(cfg)?, "") {
        None => Ok(()),
        Some(field) => Err(invalid(format!(
            "the start run was trained with another {field}; a run continues only from the same seed, world, vision, data and Stage 1 networks"
        ))),
    }
}

/// The shard files of a run's `data/` directory.
fn shards(dir: &Path) -> Result<Vec<PathBuf>, LearnError> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| io(dir, e))?
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "safetensors"))
        .collect();
    files.sort();
    Ok(files)
}

/// The newest Stage 1 checkpoint of `stage1_dir` at or before `max_step`, with its step.
fn checkpoint_at_most(stage1_dir: &Path, max_step: u64) -> Option<(u64, PathBuf)> {
    std::fs::read_dir(stage1_dir)
        .ok()?
        .flatten()
        .filter_map(|e| {
            let step = e
                .file_name()
                .to_str()?
                .strip_prefix("step-")?
                .parse::<u64>()
                .ok()?;
            let dir = e.path();
            checkpoint::load_config(&dir).ok()?;
            Some((step, dir))
        })
        .filter(|(s, _)| *s <= max_step)
        .max_by_key(|(s, _)| *s)
}

fn copy_dir(from: &Path, to: &Path) -> Result<(), LearnError> {
    let tmp = to.with_extension("seeding");
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(|e| io(&tmp, e))?;
    for entry in std::fs::read_dir(from).map_err(|e| io(from, e))?.flatten() {
        let p = entry.path();
        if p.is_file() {
            std::fs::copy(&p, tmp.join(entry.file_name())).map_err(|e| io(&p, e))?;
        }
    }
    std::fs::rename(&tmp, to).map_err(|e| io(to, e))
}

/// Seeds `run` (a run of `cfg`) from the finished run in `start`, unless it was seeded
/// before. Fails naming `start_from` when `start` is not a PVN2 run, was trained with an
/// incompatible config, has no Stage 1 checkpoint at or before `cfg`'s step count, or when
/// `run` already holds flights or a Stage 1 of its own.
pub fn seed_run(
    run: &RunDir,
    cfg: &Pvn2TrainConfig,
    start: &Path,
) -> Result<StartRecord, LearnError> {
    let record_path = run.path(START_FILE);
    let from = start.display().to_string();
    if record_path.exists() {
        let text = std::fs::read_to_string(&record_path).map_err(|e| io(&record_path, e))?;
        let rec: StartRecord = serde_json::from_str(&text).map_err(|e| io(&record_path, e))?;
        if rec.from != from {
            return Err(invalid(format!(
                "this run started from {}; resume it with the same start",
                rec.from
            )));
        }
        return Ok(rec);
    }
    let source = RunDir::existing(start).map_err(|e| invalid(e.to_string()))?;
    let start_cfg: Pvn2TrainConfig = source
        .read_config()
        .map_err(|e| invalid(format!("{from} is not a PVN2 run: {e}")))?;
    check_compatible(&start_cfg, cfg)?;
    let (step, ck) = checkpoint_at_most(&source.path("stage1"), cfg.stage1_training.steps as u64)
        .ok_or_else(|| {
        invalid(format!(
            "{from} has no Stage 1 checkpoint at or before step {}",
            cfg.stage1_training.steps
        ))
    })?;
    let mine = StepCheckpoints::new(&run.path("stage1"));
    if let Some(own) = mine.latest()
        && own != mine.dir(step)
    {
        return Err(invalid(
            "this run directory already trained a Stage 1 of its own; use a new output directory",
        ));
    }
    let (src_data, dst_data) = (source.path("data"), run.path("data"));
    let files = shards(&src_data)?;
    if files.is_empty() {
        return Err(invalid(format!("{from} holds no oracle flights")));
    }
    std::fs::create_dir_all(&dst_data).map_err(|e| io(&dst_data, e))?;
    for f in &files {
        let Some(name) = f.file_name() else { continue };
        let to = dst_data.join(name);
        let len = |p: &Path| std::fs::metadata(p).map(|m| m.len()).ok();
        if to.exists() {
            if len(&to) != len(f) {
                return Err(invalid(format!(
                    "this run directory already holds other oracle flights ({}); use a new output directory",
                    to.display()
                )));
            }
            continue;
        }
        if std::fs::hard_link(f, &to).is_err() {
            std::fs::copy(f, &to).map_err(|e| io(f, e))?;
        }
    }
    let target = mine.dir(step);
    if !target.exists() {
        std::fs::create_dir_all(mine.root()).map_err(|e| io(mine.root(), e))?;
        copy_dir(&ck, &target)?;
    }
    let rec = StartRecord {
        from,
        stage1_step: step,
    };
    let json = serde_json::to_vec_pretty(&rec).map_err(|e| io(&record_path, e))?;
    write_atomic(&record_path, &json)?;
    Ok(rec)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_difference_names_the_leaf() {
        let a = serde_json::json!({"a": {"b": 1, "c": [1, 2]}, "d": 3});
        let mut b = a.clone();
        assert_eq!(first_difference(&a, &b, ""), None);
        b["a"]["c"] = serde_json::json!([1, 3]);
        assert_eq!(first_difference(&a, &b, "").as_deref(), Some("a.c"));
        b = a.clone();
        b["e"] = serde_json::json!(0);
        assert_eq!(first_difference(&a, &b, "").as_deref(), Some("e"));
    }

    /// Stage 2, the method and the Stage 1 step count may differ; the data, the seed or the
    /// networks may not, and the error names the field.
    #[test]
    fn compatibility_allows_a_new_method_and_more_steps_only() {
        let start = Pvn2TrainConfig::default();
        let mut cfg = start.clone();
        cfg.method = super::super::config::Pvn2Method::Sureal;
        cfg.stage1_training.steps += 500;
        cfg.stage2_training.steps = 10;
        assert!(check_compatible(&start, &cfg).is_ok());
        cfg.data.episodes += 1;
        let e = check_compatible(&start, &cfg).err().map(|e| e.to_string());
        assert!(
            e.as_deref()
                .is_some_and(|e| e.contains("start_from") && e.contains("data.episodes")),
            "{e:?}"
        );
        let mut cfg = start.clone();
        cfg.stage1_training.learning_rate *= 2.0;
        assert!(check_compatible(&start, &cfg).is_err());
    }
}
