//! Oracle data for PVN2 (REFERENCE.md A): drif's carrot planner flies rendered arena
//! episodes over generated instructions (1-2 merged segments in `arena-cage`, as the preset
//! says), and every 0.5 s action step is recorded: the first-person frame the step starts
//! from, the pose and the oracle's action. Episodes keep their instruction text and
//! ground-truth path, from which Stage 1's visitation labels are built. A batch of episodes is
//! stored as one safetensors shard (readable from Python): tensors `rgb` `[n, h, w, 3]` u8,
//! `pose` `[n, 6]` f32 (x, y, z metres, yaw, pitch, roll radians; world ENU), `action` `[n, 3]` f32 (forward
//! m/s, yaw rate rad/s, stop 0/1), `episode` `[n]` i64 (index into the episodes), and the
//! episodes themselves as JSON in the metadata key `episodes`.

use std::collections::HashMap;

use aviary_proto::{Action, EpisodeSpec, Point2, VelocityCommand};
use aviary_sim::episode::vision::{BatchImagePolicy, ImageEpisodes, VisionConfig};
use aviary_sim::episode::{Command, Episode, Task};
use aviary_sim::episode::{ExpertPolicy, Policy};
use aviary_sim::render::{Frame, Renderer};
use safetensors::{Dtype, SafeTensors, tensor::TensorView};
use serde::{Deserialize, Serialize};

use crate::LearnError;
pub use crate::arena_specs::{oracle_specs, oracle_specs_in};

/// One recorded action step.
#[derive(Debug, Clone, PartialEq)]
pub struct OracleStep {
    /// The frame the step starts from, RGB8 row-major.
    pub rgb: Vec<u8>,
    /// Position (x, y, metres) and yaw (radians) at the frame.
    pub pose: [f32; 6],
    /// The oracle's action: forward speed m/s, yaw rate rad/s, stop (0 or 1).
    pub action: [f32; 3],
}

/// Where one landmark of a flight's layout stands and what it is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LandmarkLabel {
    /// Its class ([`aviary_sim::world::landmarks::class_index`]).
    pub class: usize,
    /// Base centre on the ground plane, metres (world ENU).
    pub position: Point2,
    /// Footprint radius, metres.
    pub radius: f64,
}

impl LandmarkLabel {
    /// The labels of an arena's landmarks, and the classes its instruction mentions.
    pub fn of_task(a: &aviary_sim::episode::ArenaTask) -> (Vec<Self>, Vec<usize>) {
        use aviary_sim::world::landmarks::class_index;
        let labels = a
            .arena
            .landmarks
            .iter()
            .filter_map(|l| {
                Some(Self {
                    class: class_index(l.def.name)?,
                    position: [l.position.x, l.position.y],
                    radius: l.radius,
                })
            })
            .collect();
        let class_of = |id: u32| {
            a.arena
                .landmarks
                .iter()
                .find(|l| l.object_id == id)
                .and_then(|l| class_index(l.def.name))
        };
        let mut mentioned: Vec<usize> = Vec::new();
        for s in &a.instruction.segments {
            for c in s.landmarks.iter().filter_map(|&id| class_of(id)) {
                if !mentioned.contains(&c) {
                    mentioned.push(c);
                }
            }
        }
        (labels, mentioned)
    }
}

/// One oracle flight.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OracleEpisode {
    /// Episode seed (layout, instruction and scene).
    pub seed: u64,
    /// The instruction.
    pub instruction: String,
    /// Instruction segments merged into it.
    pub segments: usize,
    /// Ground-truth path on the ground plane, metres (world ENU).
    pub path: Vec<Point2>,
    /// Whether the oracle stopped at the goal.
    pub success: bool,
    /// Lower corner of the world's area, metres.
    pub bounds_min: Point2,
    /// Upper corner of the world's area, metres.
    pub bounds_max: Point2,
    /// The layout's landmarks (the labels of Stage 1's auxiliary losses); empty in shards
    /// recorded before they were kept.
    #[serde(default)]
    pub landmarks: Vec<LandmarkLabel>,
    /// Classes of the landmarks the instruction mentions, in order of mention (empty when
    /// unknown, e.g. an instruction file without segment landmarks).
    #[serde(default)]
    pub mentioned: Vec<usize>,
    /// The recorded steps (not in the JSON: they are the shard's tensors).
    #[serde(skip)]
    pub steps: Vec<OracleStep>,
}

/// The carrot planner of every episode in a rendered batch, recording each step.
struct OracleBatch {
    experts: Vec<ExpertPolicy>,
    steps: Vec<Vec<OracleStep>>,
}

impl BatchImagePolicy for OracleBatch {
    fn act_batch(
        &mut self,
        ids: &[usize],
        episodes: &[&Episode],
        frames: &[Frame],
    ) -> Vec<Command> {
        let mut out = Vec::with_capacity(ids.len());
        for ((&i, ep), frame) in ids.iter().zip(episodes).zip(frames) {
            let command = self.experts[i].act(ep);
            let v = match &command {
                Command::Action(Action::Velocity(v)) => *v,
                _ => VelocityCommand {
                    v_forward: 0.0,
                    yaw_rate: 0.0,
                    stop: true,
                },
            };
            let pose = ep.pose();
            self.steps[i].push(OracleStep {
                rgb: frame.rgb.clone(),
                pose: [
                    pose.position[0] as f32,
                    pose.position[1] as f32,
                    pose.position[2] as f32,
                    pose.yaw as f32,
                    pose.pitch as f32,
                    pose.roll as f32,
                ],
                action: [
                    v.v_forward as f32,
                    v.yaw_rate as f32,
                    f32::from(u8::from(v.stop)),
                ],
            });
            out.push(command);
        }
        out
    }
}

/// Flies the oracle on arena `specs` as one rendered batch and records every step.
pub fn record_oracle(
    renderer: &mut Renderer,
    specs: &[EpisodeSpec],
    vision: &VisionConfig,
) -> Result<Vec<OracleEpisode>, LearnError> {
    let eps =
        ImageEpisodes::new(specs, vision.clone()).map_err(|e| LearnError::Sim(e.to_string()))?;
    record_oracle_episodes(renderer, eps)
}

/// Flies the oracle on already-built arena episodes (e.g. from an instruction file).
pub fn record_oracle_episodes(
    renderer: &mut Renderer,
    mut eps: ImageEpisodes,
) -> Result<Vec<OracleEpisode>, LearnError> {
    let n = eps.episodes().len();
    let mut batch = OracleBatch {
        experts: (0..n).map(|_| ExpertPolicy::new()).collect(),
        steps: vec![Vec::new(); n],
    };
    eps.run_batched(renderer, &mut batch)
        .map_err(|e| LearnError::Sim(e.to_string()))?;
    let mut out = Vec::with_capacity(n);
    for (ep, steps) in eps.episodes().iter().zip(batch.steps) {
        let Task::Arena(a) = ep.task() else {
            return Err(LearnError::Sim(format!(
                "episode {} is not an arena episode: the oracle flies instructions",
                ep.spec().seed
            )));
        };
        let (landmarks, mentioned) = LandmarkLabel::of_task(a);
        out.push(OracleEpisode {
            seed: ep.spec().seed,
            instruction: a.instruction.text.clone(),
            segments: a.instruction.segments.len(),
            path: a.instruction.path.iter().map(|p| [p.x, p.y]).collect(),
            success: ep.summary().success,
            bounds_min: [a.arena.world.bounds_min.x, a.arena.world.bounds_min.y],
            bounds_max: [a.arena.world.bounds_max.x, a.arena.world.bounds_max.y],
            landmarks,
            mentioned,
            steps,
        });
    }
    Ok(out)
}

fn view(dtype: Dtype, shape: Vec<usize>, data: &[u8]) -> Result<TensorView<'_>, String> {
    TensorView::new(dtype, shape, data).map_err(|e| e.to_string())
}

/// Encodes `episodes` (frames of `width x height`) as one safetensors shard.
pub fn encode_shard(
    episodes: &[OracleEpisode],
    width: usize,
    height: usize,
) -> Result<Vec<u8>, String> {
    let n: usize = episodes.iter().map(|e| e.steps.len()).sum();
    let mut rgb = Vec::with_capacity(n * width * height * 3);
    let mut pose = Vec::with_capacity(n * 24);
    let mut action = Vec::with_capacity(n * 12);
    let mut episode = Vec::with_capacity(n * 8);
    for (i, e) in episodes.iter().enumerate() {
        for s in &e.steps {
            if s.rgb.len() != width * height * 3 {
                return Err(format!(
                    "episode {}: a frame is not {width}x{height} RGB",
                    e.seed
                ));
            }
            rgb.extend_from_slice(&s.rgb);
            pose.extend(s.pose.iter().flat_map(|v| v.to_le_bytes()));
            action.extend(s.action.iter().flat_map(|v| v.to_le_bytes()));
            episode.extend((i as i64).to_le_bytes());
        }
    }
    let tensors = vec![
        ("action", view(Dtype::F32, vec![n, 3], &action)?),
        ("episode", view(Dtype::I64, vec![n], &episode)?),
        ("pose", view(Dtype::F32, vec![n, 6], &pose)?),
        ("rgb", view(Dtype::U8, vec![n, height, width, 3], &rgb)?),
    ];
    let meta = serde_json::to_string(episodes).map_err(|e| e.to_string())?;
    let info = HashMap::from([
        ("episodes".to_string(), meta),
        ("format".to_string(), "aviary-pvn-oracle-2".to_string()),
    ]);
    safetensors::serialize(tensors, Some(info)).map_err(|e| e.to_string())
}

/// Decodes a shard written by [`encode_shard`].
pub fn decode_shard(bytes: &[u8]) -> Result<Vec<OracleEpisode>, String> {
    let (_, meta) =
        SafeTensors::read_metadata(bytes).map_err(|e| format!("not safetensors: {e}"))?;
    let info = meta.metadata().clone().unwrap_or_default();
    if info.get("format").map(String::as_str) != Some("aviary-pvn-oracle-2") {
        return Err("not an aviary PVN2 oracle shard (metadata format)".into());
    }
    let mut episodes: Vec<OracleEpisode> =
        serde_json::from_str(info.get("episodes").map_or("[]", String::as_str))
            .map_err(|e| format!("episodes: {e}"))?;
    let st = SafeTensors::deserialize(bytes).map_err(|e| format!("not safetensors: {e}"))?;
    let get = |name: &str| st.tensor(name).map_err(|e| format!("{name}: {e}"));
    let (rgb, pose, action, index) = (get("rgb")?, get("pose")?, get("action")?, get("episode")?);
    let shape = rgb.shape().to_vec();
    let [n, h, w, 3] = shape[..] else {
        return Err(format!("rgb: shape {shape:?} is not [n, h, w, 3]"));
    };
    let f32s = |d: &[u8]| {
        d.chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect::<Vec<_>>()
    };
    let (pose, action) = (f32s(pose.data()), f32s(action.data()));
    let index: Vec<i64> = index
        .data()
        .chunks_exact(8)
        .map(|c| i64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
        .collect();
    if pose.len() != n * 6 || action.len() != n * 3 || index.len() != n {
        return Err(format!("tensor lengths disagree with {n} steps"));
    }
    let px = h * w * 3;
    for k in 0..n {
        let e = usize::try_from(index[k])
            .ok()
            .and_then(|i| episodes.get_mut(i))
            .ok_or_else(|| format!("step {k}: episode {} out of range", index[k]))?;
        e.steps.push(OracleStep {
            rgb: rgb.data()[k * px..(k + 1) * px].to_vec(),
            pose: std::array::from_fn(|j| pose[6 * k + j]),
            action: [action[3 * k], action[3 * k + 1], action[3 * k + 2]],
        });
    }
    Ok(episodes)
}
