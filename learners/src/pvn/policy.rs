//! PVN2 flying in closed loop: each rendered frame goes through the feature net, is projected
//! onto the flight's global map and integrated, LingUNet predicts the visitation distributions
//! under the instruction, and Stage 2 turns them into a velocity command. Batches of episodes
//! fly together (one feature-net, LingUNet and control-net call per step for all of them); each
//! episode keeps its own map between steps. Optionally records every step's predicted
//! distributions on the global map, for episode logs.

use aviary_proto::{Action, VelocityCommand};
use aviary_sim::episode::vision::{BatchImagePolicy, VisionConfig};
use aviary_sim::episode::{Command, Episode, Task};
use aviary_sim::render::Frame;
use burn::tensor::activation::softmax;
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use crate::tensors::ImageSize;
use crate::tensors::{rgb_batch, to_vec};

use super::control::{ControlInput, ControlNet, greedy_decisions};
use super::few_shot::{FewShotGrounder, MaskMap, SpottedInstruction, planes_tensor};
use super::labels::goal_label;
use super::stage1::{EgoStep, FlightMap, Stage1, Stage1Config, StepGeometry, global_grid};
use super::visitation::label_batch;
use crate::ground_map::grid::MapGrid;
use crate::ground_map::projection::map_transform;
use crate::grounding::encode_placeholders;
use crate::lingunet::VisitationLogits;
use crate::text::Vocabulary;

/// A trained PVN2: both stages and the vocabulary they were trained with.
#[derive(Debug, Clone)]
pub struct Pvn2Networks {
    /// Stage 1's sizes.
    pub cfg: Stage1Config,
    /// Stage 1 (feature net, text encoder, LingUNet).
    pub stage1: Stage1,
    /// Stage 2.
    pub control: ControlNet,
    /// The training instructions' vocabulary.
    pub vocab: Vocabulary,
    /// Few-shot PVN2's grounding networks and object database (`None` for plain PVN2).
    pub grounder: Option<FewShotGrounder>,
}

/// One step's predicted distributions on the global map (the map frame: row 0 at the
/// world's lower y edge, column 0 at its lower x edge; see [`MapGrid`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VisitationFrame {
    /// Sim time of the step, seconds.
    pub t: f64,
    /// Trajectory-visitation probability per global cell, row-major.
    pub trajectory: Vec<f32>,
    /// Goal probability per global cell.
    pub goal: Vec<f32>,
    /// P(the trajectory leaves the observed region), P(the goal is outside it).
    pub outside: [f32; 2],
    /// Few-shot PVN2: the grounding map on the global grid (per cell, the largest
    /// accumulated mask of any of the instruction's references).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grounding: Option<Vec<f32>>,
}

/// The predicted distributions of one flight.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VisitationTrace {
    /// Cells across the global map.
    pub cells: usize,
    /// The map's lower corner, metres (world ENU).
    pub origin: [f64; 2],
    /// The map's side, metres.
    pub side_m: f64,
    /// One frame per action step.
    pub steps: Vec<VisitationFrame>,
}

/// A few-shot flight's instruction and its accumulated reference masks.
struct GroundedFlight {
    spotted: SpottedInstruction,
    words: Vec<usize>,
    positions: Vec<usize>,
    masks: MaskMap,
}

struct Flight {
    map: FlightMap,
    grounded: Option<GroundedFlight>,
    text: Tensor<2>,
    trace: VisitationTrace,
    path: Vec<aviary_proto::Point2>,
}

/// Where the visitation distributions Stage 2 flies on come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MapSource {
    /// Stage 1's predictions (the PVN2 policy).
    Predicted,
    /// The labels of the ground-truth path under the coverage observed so far: Stage 2 on
    /// perfect maps, the upper bound of what Stage 2 can do (a diagnostic).
    GroundTruth,
}

/// PVN2 as a batch image policy for one batch of episodes.
pub struct Pvn2Policy {
    nets: Pvn2Networks,
    vision: VisionConfig,
    stop_threshold: f64,
    device: Device,
    flights: Vec<Option<Flight>>,
    record: bool,
    source: MapSource,
}

impl Pvn2Policy {
    /// The policy for a batch of `episodes` episodes, stopping when P(stop) exceeds
    /// `stop_threshold`; `record` keeps every step's distributions ([`Pvn2Policy::traces`]).
    pub fn new(
        nets: Pvn2Networks,
        vision: VisionConfig,
        stop_threshold: f64,
        device: Device,
        episodes: usize,
        record: bool,
    ) -> Self {
        Self {
            nets,
            vision,
            stop_threshold,
            device,
            flights: (0..episodes).map(|_| None).collect(),
            record,
            source: MapSource::Predicted,
        }
    }

    /// The same policy flying on maps from `source`.
    pub fn with_source(mut self, source: MapSource) -> Self {
        self.source = source;
        self
    }

    /// The recorded distributions of each episode of the batch (empty unless recording).
    pub fn traces(&self) -> Vec<Option<VisitationTrace>> {
        self.flights
            .iter()
            .map(|f| f.as_ref().filter(|_| self.record).map(|f| f.trace.clone()))
            .collect()
    }

    fn flight(&self, ep: &Episode) -> Flight {
        let (lo, hi, text, path) = match ep.task() {
            Task::Arena(a) => (
                [a.arena.world.bounds_min.x, a.arena.world.bounds_min.y],
                [a.arena.world.bounds_max.x, a.arena.world.bounds_max.y],
                a.instruction.text.as_str(),
                a.instruction.path.iter().map(|p| [p.x, p.y]).collect(),
            ),
            Task::Orchard(o) => (
                [o.orchard.world.bounds_min.x, o.orchard.world.bounds_min.y],
                [o.orchard.world.bounds_max.x, o.orchard.world.bounds_max.y],
                "",
                Vec::new(),
            ),
        };
        let global = global_grid(&self.nets.cfg, lo, hi);
        let grounded = self.nets.grounder.as_ref().map(|g| {
            // A failed spotting (it only embeds phrases) reads as an instruction without
            // references; the flight still flies.
            let spotted = g
                .spot(text, &self.device)
                .unwrap_or_else(|_| SpottedInstruction {
                    text: text.to_string(),
                    references: Vec::new(),
                });
            let (words, positions) = encode_placeholders(&self.nets.vocab, &spotted.text);
            let masks = MaskMap::new(spotted.references.len() + 1, global.cells);
            GroundedFlight {
                spotted,
                words,
                positions,
                masks,
            }
        });
        let words = match &grounded {
            Some(g) => g.words.clone(),
            None => self.nets.vocab.encode(text),
        };
        let side_m = global.cell_m * global.cells as f64;
        let trace = VisitationTrace {
            cells: global.cells,
            origin: [
                global.centre.x - side_m / 2.0,
                global.centre.y - side_m / 2.0,
            ],
            side_m,
            steps: Vec::new(),
        };
        Flight {
            map: FlightMap::new(&self.nets.cfg, global, pose_of(ep)),
            grounded,
            text: self.nets.stage1.text.forward(&[words], &self.device),
            trace,
            path,
        }
    }
}

/// The drone's pose as Stage 1 reads it: x, y, z metres, yaw, pitch, roll radians.
pub(crate) fn pose_of(ep: &Episode) -> [f32; 6] {
    let p = ep.pose();
    [
        p.position[0] as f32,
        p.position[1] as f32,
        p.position[2] as f32,
        p.yaw as f32,
        p.pitch as f32,
        p.roll as f32,
    ]
}

/// The velocity command that ends an episode where it is.
pub const STOP: VelocityCommand = VelocityCommand {
    v_forward: 0.0,
    yaw_rate: 0.0,
    stop: true,
};

/// The command that ends an episode where it is.
pub fn stop() -> Command {
    Command::Action(Action::Velocity(STOP))
}

/// Stage 1's work on one step of a batch: the predictions and Stage 2's inputs.
pub struct Stage1Step {
    /// The visitation logits over each sample's egocentric map.
    pub logits: VisitationLogits,
    /// Stage 2's inputs (from the predictions, or from labels with [`MapSource::GroundTruth`]).
    pub input: ControlInput,
    /// Each sample's egocentric grid.
    pub egos: Vec<MapGrid>,
}

impl Pvn2Policy {
    /// Runs Stage 1 on a batch's frames: each episode's map integrates its new frame, LingUNet
    /// predicts, and Stage 2's inputs are built. `None` when a flight could not be set up or
    /// the batch is empty.
    pub fn stage1_step(
        &mut self,
        ids: &[usize],
        episodes: &[&Episode],
        frames: &[Frame],
    ) -> Option<Stage1Step> {
        let first = frames.first()?;
        let size = ImageSize {
            width: first.width as usize,
            height: first.height as usize,
        };
        let images: Vec<&[u8]> = frames.iter().map(|f| f.rgb.as_slice()).collect();
        let feats = self
            .nets
            .stage1
            .features
            .as_ref()
            .map(|net| net.forward(rgb_batch(&images, size, &self.device)));
        let e = self.nets.cfg.ego_cells;
        let (mut inputs, mut texts, mut cov, mut inside, mut egos, mut labels) =
            (vec![], vec![], vec![], vec![], vec![], vec![]);
        for (k, (&id, ep)) in ids.iter().zip(episodes).enumerate() {
            if self.flights.get(id).is_none() {
                self.flights.resize_with(id + 1, || None);
            }
            if self.flights[id].is_none() {
                self.flights[id] = Some(self.flight(ep));
            }
            let flight = self.flights[id].as_mut()?;
            let step = StepGeometry::new(
                &self.nets.cfg,
                &flight.map.global,
                pose_of(ep),
                &self.vision,
            );
            let ego = match (&feats, &self.nets.grounder) {
                (Some(feats), _) => {
                    let [_, c, h, w] = feats.dims();
                    let frame = feats.clone().narrow(0, k, 1).reshape([c, h, w]);
                    flight.map.observe(frame, &step)
                }
                (None, Some(grounder)) => {
                    let g = flight.grounded.as_mut()?;
                    let masks = grounder
                        .frame_masks(&images[k..=k], &g.spotted, &self.device)
                        .ok()?
                        .pop()?;
                    let planes = g.masks.observe(&masks, &step);
                    let (coverage, inside, start) = flight.map.observe_structure(&step);
                    let mut structure = coverage.clone();
                    structure.extend_from_slice(&inside);
                    structure.extend(start);
                    let structure =
                        Tensor::from_data(TensorData::new(structure, [1, 3, e, e]), &self.device);
                    let p = g.spotted.references.len() + 1;
                    let input = self.nets.stage1.grounded_input(
                        planes_tensor(&[planes], p, e, &self.device),
                        structure,
                        &g.words,
                        &g.positions,
                    );
                    EgoStep {
                        input,
                        coverage,
                        inside,
                    }
                }
                (None, None) => return None,
            };
            inputs.push(ego.input);
            texts.push(flight.text.clone());
            if self.source == MapSource::GroundTruth {
                labels.push((
                    self.nets
                        .cfg
                        .trajectory_target(&step.ego, &flight.path, &ego.coverage),
                    goal_label(&step.ego, &flight.path, &ego.coverage),
                ));
            }
            cov.extend(ego.coverage);
            inside.extend(ego.inside);
            egos.push(step.ego);
        }
        let b = inputs.len();
        if b != ids.len() || b == 0 {
            return None;
        }
        let logits = self
            .nets
            .stage1
            .plan(Tensor::cat(inputs, 0), Tensor::cat(texts, 0));
        let plane = |v: Vec<f32>| Tensor::from_data(TensorData::new(v, [b, e, e]), &self.device);
        let input = match self.source {
            MapSource::Predicted => {
                ControlInput::from_stage1(&logits, plane(cov), plane(inside), e)
            }
            MapSource::GroundTruth => {
                let t: Vec<_> = labels.iter().map(|l| &l.0).collect();
                let g: Vec<_> = labels.iter().map(|l| &l.1).collect();
                ControlInput::from_distributions(
                    label_batch(&t, &self.device),
                    label_batch(&g, &self.device),
                    plane(cov),
                    plane(inside),
                    e,
                )
            }
        };
        Some(Stage1Step {
            logits,
            input,
            egos,
        })
    }

    /// The step's predicted distributions of each sample on its flight's global map (stamped
    /// with the episode's sim time), in the batch's order.
    pub fn global_frames(
        &self,
        step: &Stage1Step,
        ids: &[usize],
        episodes: &[&Episode],
    ) -> Vec<Option<VisitationFrame>> {
        let e = self.nets.cfg.ego_cells;
        let pt = to_vec(softmax(step.logits.trajectory.clone(), 1)).unwrap_or_default();
        let pg = to_vec(softmax(step.logits.goal.clone(), 1)).unwrap_or_default();
        let k1 = e * e + 1;
        ids.iter()
            .enumerate()
            .map(|(k, &id)| {
                let (Some(Some(f)), Some(ego)) = (self.flights.get(id), step.egos.get(k)) else {
                    return None;
                };
                let mut frame = to_global(ego, &f.map.global, &pt, &pg, k * k1, e);
                frame.t = episodes.get(k).map_or(0.0, |ep| ep.time());
                frame.grounding = f.grounded.as_ref().map(|g| {
                    let planes = g.masks.planes();
                    let refs = &planes[..planes.len().saturating_sub(1)];
                    let mut map = vec![0f32; f.map.global.len()];
                    for plane in refs {
                        for (m, v) in map.iter_mut().zip(plane) {
                            *m = m.max(*v);
                        }
                    }
                    map
                });
                Some(frame)
            })
            .collect()
    }

    /// The global map of episode `id`'s flight and its ground-truth path (world, metres), once
    /// it has flown a step.
    pub fn flight_map(&self, id: usize) -> Option<(MapGrid, Vec<aviary_proto::Point2>)> {
        let f = self.flights.get(id)?.as_ref()?;
        Some((f.map.global, f.path.clone()))
    }

    /// The networks it flies.
    pub fn networks(&self) -> &Pvn2Networks {
        &self.nets
    }
}

/// One decision of PVN2 for one episode of a batch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pvn2Decision {
    /// The velocity command (greedy: the means, stop when P(stop) passes the threshold).
    pub command: VelocityCommand,
    /// Stage 2's probability of stopping now.
    pub p_stop: f32,
}

impl Pvn2Policy {
    /// Decides one step of a batch (what [`BatchImagePolicy::act_batch`] flies), with each
    /// decision's P(stop); a recording policy also keeps the step's distributions
    /// ([`Pvn2Policy::trace`]). A step Stage 1 could not run stops every episode.
    pub fn decide(
        &mut self,
        ids: &[usize],
        episodes: &[&Episode],
        frames: &[Frame],
    ) -> Vec<Pvn2Decision> {
        if frames.is_empty() {
            return Vec::new();
        }
        let Some(step) = self.stage1_step(ids, episodes, frames) else {
            return ids
                .iter()
                .map(|_| Pvn2Decision {
                    command: STOP,
                    p_stop: 1.0,
                })
                .collect();
        };
        let decisions =
            greedy_decisions(&self.nets.control.forward(&step.input), self.stop_threshold);
        if self.record {
            let frames = self.global_frames(&step, ids, episodes);
            for (&id, frame) in ids.iter().zip(frames) {
                if let (Some(Some(f)), Some(frame)) = (self.flights.get_mut(id), frame) {
                    f.trace.steps.push(frame);
                }
            }
        }
        decisions
            .into_iter()
            .map(|(command, p_stop)| Pvn2Decision { command, p_stop })
            .collect()
    }

    /// The recorded distributions of episode `id` (empty unless recording).
    pub fn trace(&self, id: usize) -> Option<&VisitationTrace> {
        self.flights
            .get(id)?
            .as_ref()
            .filter(|_| self.record)
            .map(|f| &f.trace)
    }
}

impl BatchImagePolicy for Pvn2Policy {
    fn act_batch(
        &mut self,
        ids: &[usize],
        episodes: &[&Episode],
        frames: &[Frame],
    ) -> Vec<Command> {
        self.decide(ids, episodes, frames)
            .into_iter()
            .map(|d| Command::Action(Action::Velocity(d.command)))
            .collect()
    }
}

/// One sample's egocentric distributions (starting at `offset` in the batch's rows) resampled
/// onto the global map.
fn to_global(
    ego: &MapGrid,
    global: &MapGrid,
    pt: &[f32],
    pg: &[f32],
    offset: usize,
    e: usize,
) -> VisitationFrame {
    let back = map_transform(ego, global);
    let n2 = e * e;
    let slice = |p: &[f32]| p.get(offset..offset + n2 + 1).map(<[f32]>::to_vec);
    let (t, g) = (
        slice(pt).unwrap_or_else(|| vec![0.0; n2 + 1]),
        slice(pg).unwrap_or_else(|| vec![0.0; n2 + 1]),
    );
    // Resampling spreads a cell's probability over the coarser global cells: scale by the
    // area ratio so the map shows probability per global cell.
    let ratio = (global.cell_m / ego.cell_m).powi(2) as f32;
    let scale = |v: Vec<f32>| v.into_iter().map(|p| p * ratio).collect::<Vec<_>>();
    VisitationFrame {
        t: 0.0,
        trajectory: scale(back.sample_plane(&t[..n2])),
        goal: scale(back.sample_plane(&g[..n2])),
        outside: [t[n2], g[n2]],
        grounding: None,
    }
}
