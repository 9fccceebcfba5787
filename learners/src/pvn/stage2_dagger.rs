//! Stage 2 DAgger on ground-truth maps (drif's corl_2019 `eval_pvn2_stage2_dagger`): the
//! control network flies episodes on the oracle's visitation distributions (no rendering:
//! the maps come from the ground-truth path and the camera's geometry), and at every state it
//! visits the carrot planner says what it would do there. Those states, labelled by the
//! planner, join behaviour cloning's data, so Stage 2 learns to recover from the states its
//! own mistakes lead to (a flight that overshoots a landmark where the oracle turns in place).
//!
//! [`fly_student_and_relabel`] is the same on the maps the trained policy really flies on:
//! the whole student flies (rendered frames, Stage 1's predictions, Stage 2), so Stage 2 also
//! learns what the oracle would do in the states Stage 1's mistakes lead to, seeing the
//! blurred or wrong distributions that led there.

use aviary_proto::{Action, EpisodeSpec};
use aviary_sim::episode::vision::{BatchImagePolicy, VisionConfig};
use aviary_sim::episode::{Command, Episode, ExpertPolicy, Policy, Task};
use aviary_sim::render::{Frame, Renderer};
use burn::tensor::{Device, Tensor};

use crate::LearnError;

use super::control::{ControlInput, ControlNet, greedy_commands};
use super::labels::goal_label;
use super::oracle_data::{OracleEpisode, OracleStep};
use super::policy::{Pvn2Networks, Pvn2Policy, pose_of, stop};
use super::stage1::{FlightMap, Stage1Config, StepGeometry, global_grid};
use super::visitation::label_batch;

/// One flight under way.
struct Flight {
    episode: Episode,
    expert: ExpertPolicy,
    map: FlightMap,
    record: OracleEpisode,
}

/// The planner's action as the `[v, w, stop]` triple the recorded steps store.
fn action_of(command: &Command) -> [f32; 3] {
    match command {
        Command::Action(Action::Velocity(v)) => [
            v.v_forward as f32,
            v.yaw_rate as f32,
            f32::from(u8::from(v.stop)),
        ],
        _ => [0.0, 0.0, 1.0],
    }
}

/// Flies `specs` with `net` on ground-truth maps (stopping when P(stop) exceeds
/// `stop_threshold`) and returns each flight's visited states, each labelled with the carrot
/// planner's action there (`success`: whether the network's flight stopped at the goal).
pub fn fly_and_relabel(
    cfg: &Stage1Config,
    vision: &VisionConfig,
    net: &ControlNet,
    specs: &[EpisodeSpec],
    stop_threshold: f64,
    device: &Device,
) -> Result<Vec<OracleEpisode>, LearnError> {
    let sim = |e: aviary_sim::SimError| LearnError::Sim(e.to_string());
    let mut flights = Vec::with_capacity(specs.len());
    for spec in specs {
        let episode = Episode::new(spec).map_err(sim)?;
        let Task::Arena(a) = episode.task() else {
            return Err(LearnError::Sim(format!(
                "episode {} is not an arena episode: Stage 2 DAgger flies instructions",
                spec.seed
            )));
        };
        let bounds_min = [a.arena.world.bounds_min.x, a.arena.world.bounds_min.y];
        let bounds_max = [a.arena.world.bounds_max.x, a.arena.world.bounds_max.y];
        let record = OracleEpisode {
            seed: spec.seed,
            instruction: a.instruction.text.clone(),
            segments: a.instruction.segments.len(),
            path: a.instruction.path.iter().map(|p| [p.x, p.y]).collect(),
            success: false,
            bounds_min,
            bounds_max,
            landmarks: Vec::new(),
            mentioned: Vec::new(),
            steps: Vec::new(),
        };
        let map = FlightMap::new(
            cfg,
            global_grid(cfg, bounds_min, bounds_max),
            pose_of(&episode),
        );
        flights.push(Flight {
            episode,
            expert: ExpertPolicy::new(),
            map,
            record,
        });
    }
    let e = cfg.ego_cells;
    loop {
        let live: Vec<usize> = (0..flights.len())
            .filter(|&i| flights[i].episode.outcome().is_none())
            .collect();
        if live.is_empty() {
            break;
        }
        let (mut traj, mut goal, mut cov, mut inside) = (vec![], vec![], vec![], vec![]);
        for &i in &live {
            let f = &mut flights[i];
            let pose = pose_of(&f.episode);
            let step = StepGeometry::new(cfg, &f.map.global, pose, vision);
            let (c, ins, _) = f.map.observe_structure(&step);
            traj.push(cfg.trajectory_target(&step.ego, &f.record.path, &c));
            goal.push(goal_label(&step.ego, &f.record.path, &c));
            cov.extend(c);
            inside.extend(ins);
            let label = f.expert.act(&f.episode);
            f.record.steps.push(OracleStep {
                rgb: Vec::new(),
                pose,
                action: action_of(&label),
            });
        }
        let b = live.len();
        let plane = |v: Vec<f32>| {
            Tensor::<3>::from_data(burn::tensor::TensorData::new(v, [b, e, e]), device)
        };
        let x = ControlInput::from_distributions(
            label_batch(&traj.iter().collect::<Vec<_>>(), device),
            label_batch(&goal.iter().collect::<Vec<_>>(), device),
            plane(cov),
            plane(inside),
            e,
        );
        let commands = greedy_commands(&net.forward(&x), stop_threshold);
        for (&i, v) in live.iter().zip(commands) {
            let f = &mut flights[i];
            let command = Command::Action(Action::Velocity(v));
            f.episode.step(&command).map_err(sim)?;
        }
    }
    Ok(flights
        .into_iter()
        .map(|mut f| {
            f.record.success = f.episode.summary().success;
            f.record
        })
        .collect())
}

/// What the whole student's DAgger flights give Stage 2: at each step of the batch, Stage 2's
/// inputs from Stage 1's predictions (one row per flight still flying) and the carrot
/// planner's action for each of those flights.
#[derive(Debug)]
pub struct StudentRelabels {
    /// One entry per decision step of a batch.
    pub steps: Vec<(ControlInput, Vec<[f32; 3]>)>,
    /// Flights flown.
    pub flights: usize,
    /// Flights that stopped at the goal.
    pub reached: usize,
}

/// PVN2 flying on its own predictions while the carrot planner, one per flight, says what it
/// would do at every state.
struct RelabellingPolicy {
    inner: Pvn2Policy,
    stop_threshold: f64,
    experts: Vec<ExpertPolicy>,
    steps: Vec<(ControlInput, Vec<[f32; 3]>)>,
}

impl BatchImagePolicy for RelabellingPolicy {
    fn act_batch(
        &mut self,
        ids: &[usize],
        episodes: &[&Episode],
        frames: &[Frame],
    ) -> Vec<Command> {
        let Some(step) = self.inner.stage1_step(ids, episodes, frames) else {
            return ids.iter().map(|_| stop()).collect();
        };
        let labels = ids
            .iter()
            .zip(episodes)
            .map(|(&id, ep)| {
                if self.experts.len() <= id {
                    self.experts.resize_with(id + 1, ExpertPolicy::new);
                }
                action_of(&self.experts[id].act(ep))
            })
            .collect();
        let out = self.inner.networks().control.forward(&step.input);
        let commands = greedy_commands(&out, self.stop_threshold);
        self.steps.push((step.input, labels));
        commands
            .into_iter()
            .map(|v| Command::Action(Action::Velocity(v)))
            .collect()
    }
}

/// Flies `specs` with the whole student `nets` (rendered with `vision`, `batch` flights at a
/// time, stopping when P(stop) exceeds `stop_threshold`) and labels every state it visits
/// with the carrot planner's action there; Stage 2's inputs are Stage 1's predictions.
pub fn fly_student_and_relabel(
    renderer: &mut Renderer,
    nets: &Pvn2Networks,
    vision: &VisionConfig,
    specs: &[EpisodeSpec],
    stop_threshold: f64,
    batch: usize,
    device: &Device,
) -> Result<StudentRelabels, LearnError> {
    let sim = |e: aviary_sim::SimError| LearnError::Sim(e.to_string());
    let mut out = StudentRelabels {
        steps: Vec::new(),
        flights: 0,
        reached: 0,
    };
    for chunk in specs.chunks(batch.max(1)) {
        let episodes = chunk
            .iter()
            .map(Episode::new)
            .collect::<Result<Vec<_>, _>>()
            .map_err(sim)?;
        let mut policy = RelabellingPolicy {
            inner: Pvn2Policy::new(
                nets.clone(),
                vision.clone(),
                stop_threshold,
                device.clone(),
                episodes.len(),
                false,
            ),
            stop_threshold,
            experts: Vec::new(),
            steps: Vec::new(),
        };
        let flown = super::eval::fly(renderer, episodes, vision, &mut policy)?;
        out.flights += flown.len();
        out.reached += flown.iter().filter(|e| e.summary().success).count();
        out.steps.append(&mut policy.steps);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pvn::oracle_data::oracle_specs;
    use aviary_proto::WorldKind;

    #[test]
    fn every_visited_state_is_labelled_by_the_planner() -> Result<(), LearnError> {
        let device = Device::flex();
        let cfg = Stage1Config::default();
        let net = crate::seeded_init::seeded(&device, 3, ControlNet::new);
        let specs = oracle_specs(WorldKind::ArenaCage, 40, 3);
        let flown = fly_and_relabel(&cfg, &VisionConfig::default(), &net, &specs, 0.5, &device)?;
        assert_eq!(flown.len(), 3);
        for f in &flown {
            assert!(!f.steps.is_empty());
            // The first state is the start: the planner's first action ramps up from rest.
            let first = f.steps[0].action;
            assert!(
                first[0] >= 0.0 && first[0] <= 0.7 && first[2] == 0.0,
                "{first:?}"
            );
            // Poses follow the network's flight: they change from step to step unless it
            // stopped at once.
            if f.steps.len() > 2 {
                assert_ne!(f.steps[0].pose, f.steps[2].pose);
            }
        }
        Ok(())
    }

    /// The whole untrained student flying two layouts: one label per flight still flying at
    /// every step (the first state is the start, where the planner ramps up from rest), inputs
    /// shaped as Stage 2 reads them, and the same seed gives the same rows.
    #[test]
    fn every_state_the_student_visits_is_labelled_by_the_planner() -> Result<(), LearnError> {
        use crate::seeded_init::seeded;
        use crate::tensors::to_vec;
        use crate::text::Vocabulary;
        let device = Device::flex();
        let specs = oracle_specs(WorldKind::ArenaCage, 41, 2);
        let cfg = Stage1Config::default();
        let vocab = Vocabulary::build(["go to the tree and stop"], 1);
        let nets = Pvn2Networks {
            stage1: seeded(&device, 5, |d| cfg.init(vocab.len(), d)),
            cfg,
            control: seeded(&device, 6, ControlNet::new),
            vocab,
            grounder: None,
        };
        let mut renderer = Renderer::new().map_err(|e| LearnError::Sim(e.to_string()))?;
        let vision = VisionConfig::default();
        let mut fly =
            || fly_student_and_relabel(&mut renderer, &nets, &vision, &specs, 0.5, 2, &device);
        let a = fly()?;
        assert_eq!(a.flights, 2);
        assert!(a.reached <= 2);
        let (first, labels) = a.steps.first().ok_or(LearnError::Sim("no steps".into()))?;
        assert_eq!(labels.len(), 2);
        assert_eq!(first.visitation.dims()[0], 2);
        for l in labels {
            assert!(l[0] >= 0.0 && l[0] <= 0.7 && l[2] == 0.0, "{l:?}");
        }
        for (x, labels) in &a.steps {
            assert_eq!(x.visitation.dims()[0], labels.len());
            assert_eq!(x.outside.dims(), [labels.len(), 2]);
        }
        let b = fly()?;
        assert_eq!(a.steps.len(), b.steps.len());
        for ((xa, la), (xb, lb)) in a.steps.iter().zip(&b.steps) {
            assert_eq!(la, lb);
            assert_eq!(
                to_vec(xa.visitation.clone())?,
                to_vec(xb.visitation.clone())?
            );
        }
        Ok(())
    }
}
