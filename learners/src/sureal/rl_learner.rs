//! SuReAL's reinforcement learner: Stage 2 trained by PPO on rollouts flown with a frozen
//! Stage 1 (whose newest weights the caller swaps in between iterations), from intrinsic
//! rewards only.

use aviary_proto::WorldKind;
use aviary_sim::episode::Episode;
use aviary_sim::episode::vision::VisionConfig;
use aviary_sim::render::Renderer;
use burn::module::Module;
use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use crate::LearnError;
use crate::checkpoint::{self, Architecture, CheckpointConfig};
use crate::pvn::control::ControlNet;
use crate::pvn::eval::fly;
use crate::pvn::oracle_data::oracle_specs;
use crate::pvn::policy::Pvn2Networks;
use crate::rl::ppo::{Ppo, PpoBatch, PpoState, PpoStats};
use crate::rl::returns::discounted_returns;

use super::rollout::{RlEpisode, RlRolloutPolicy, RlStep, evaluate_steps};
pub use crate::pvn::sureal_config::RlLearnerConfig;

/// What one PPO iteration flew and learned.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RlIterationReport {
    /// Iteration number (0-based, over the learner's life).
    pub iteration: u64,
    /// RL epoch of the iteration.
    pub epoch: u64,
    /// Mean undiscounted return per episode.
    pub mean_return: f64,
    /// Mean decisions per episode.
    pub mean_steps: f64,
    /// Fraction of episodes Stage 2 ended by stopping.
    pub stopped: f64,
    /// Fraction that left the ground-truth path.
    pub left_path: f64,
    /// Fraction the simulator scored a success (stopped within the goal radius).
    pub success: f64,
    /// Mean reward components per episode: visitation, exploration, stop, step, action and
    /// off-path.
    pub components: [f64; 6],
    /// The PPO update's statistics.
    pub ppo: PpoStats,
    /// Success rate of the greedy policy (Normal means, stop at P > 0.5) on held-out
    /// instructions, on the iterations SuReAL evaluates (`eval_every`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eval_success: Option<f64>,
    /// Its mean EMD to the ground-truth path, metres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eval_emd_m: Option<f64>,
}

/// The RL learner's state: Stage 2 under training, PPO's optimiser, the counters.
pub struct RlLearner {
    cfg: RlLearnerConfig,
    net: ControlNet,
    ppo: Ppo,
    iteration: u64,
    device: Device,
}

impl RlLearner {
    /// A learner that starts from `control` (a behaviour-cloned Stage 2, or fresh weights) on
    /// `device`; `seed` fixes PPO's shuffles and the action samples.
    pub fn new(
        cfg: RlLearnerConfig,
        control: ControlNet,
        device: &Device,
        seed: u64,
    ) -> Result<Self, LearnError> {
        let ad = device.clone().autodiff();
        Ok(Self {
            ppo: Ppo::new(cfg.ppo.clone(), seed)?,
            net: control.train().fork(&ad),
            cfg,
            iteration: 0,
            device: device.clone(),
        })
    }

    /// A learner that continues from a checkpoint's `state` (the control net must carry its
    /// parameter ids) at iteration `iteration`.
    pub fn resume(
        cfg: RlLearnerConfig,
        control: ControlNet,
        device: &Device,
        seed: u64,
        state: PpoState,
        iteration: u64,
    ) -> Result<Self, LearnError> {
        let mut l = Self::new(cfg.clone(), control, device, seed)?;
        l.ppo = Ppo::resume(cfg.ppo, seed, state)?;
        l.iteration = iteration;
        Ok(l)
    }

    /// Saves the learner into checkpoint `dir`: Stage 2 (with its parameter ids), PPO's Adam
    /// state and update count, the iterations done.
    pub fn save(&self, dir: &std::path::Path) -> Result<(), LearnError> {
        let state = self.ppo.state()?;
        let mut ck = CheckpointConfig::new(
            Architecture::fixed(ControlNet::ARCHITECTURE),
            self.iteration,
        );
        ck.metadata = serde_json::json!({ "ppo_updates": state.updates });
        checkpoint::save(dir, &ck, &self.net, Some(state.optimizer))
    }

    /// The learner saved in `dir` by [`RlLearner::save`], continuing with `cfg` and `seed`.
    pub fn load(
        cfg: RlLearnerConfig,
        dir: &std::path::Path,
        device: &Device,
        seed: u64,
    ) -> Result<Self, LearnError> {
        let bad = |problem: &str| LearnError::Checkpoint {
            path: dir.display().to_string(),
            problem: problem.into(),
        };
        let ck = checkpoint::load_config(dir)?;
        if ck.model != Architecture::fixed(ControlNet::ARCHITECTURE) {
            return Err(bad("is not a Stage 2 checkpoint"));
        }
        let updates = ck
            .metadata
            .get("ppo_updates")
            .and_then(serde_json::Value::as_u64)
            .ok_or_else(|| bad("has no PPO update count"))?;
        let optimizer =
            checkpoint::load_optimizer(dir)?.ok_or_else(|| bad("has no PPO optimiser state"))?;
        let control = checkpoint::load_weights(dir, ControlNet::new(device), true)?;
        let state = PpoState { updates, optimizer };
        Self::resume(cfg, control, device, seed, state, ck.step)
    }

    /// Stage 2 as it is now, for inference.
    pub fn control(&self) -> ControlNet {
        self.net.valid()
    }

    /// PPO's resumable state.
    pub fn ppo_state(&self) -> Result<PpoState, LearnError> {
        self.ppo.state()
    }

    /// The arena family its rollouts fly in.
    pub fn world(&self) -> WorldKind {
        self.cfg.world
    }

    /// Iterations done.
    pub fn iterations(&self) -> u64 {
        self.iteration
    }

    /// One PPO iteration: `cfg.rollouts` episodes flown with `stage1`'s Stage 1 (frozen) and
    /// the current Stage 2 sampling its actions, then one update. Returns the report and the
    /// rollouts; with `record_states` each carries its visited frames and poses
    /// ([`RlEpisode::visited`], the data SuReAL's supervised learner adds).
    pub fn iteration(
        &mut self,
        renderer: &mut Renderer,
        stage1: &Pvn2Networks,
        vision: &VisionConfig,
        record_states: bool,
    ) -> Result<(RlIterationReport, Vec<RlEpisode>), LearnError> {
        let n = self.cfg.rollouts.max(1);
        let specs = oracle_specs(
            self.cfg.world,
            self.cfg.first_seed + self.iteration * n as u64,
            n,
        );
        let episodes: Vec<Episode> = specs
            .iter()
            .map(|s| Episode::new(s).map_err(|e| LearnError::Sim(e.to_string())))
            .collect::<Result<_, _>>()?;
        let nets = Pvn2Networks {
            control: self.control(),
            ..stage1.clone()
        };
        let mut policy = RlRolloutPolicy::new(
            nets,
            vision.clone(),
            self.cfg.rewards.clone(),
            aviary_sim::rng::stream(self.cfg.first_seed ^ self.iteration, 0x51),
            self.device.clone(),
            n,
        );
        if record_states {
            policy = policy.recording_states();
        }
        let flown = fly(renderer, episodes, vision, &mut policy)?;
        let rollouts = policy.finish(&flown)?;

        let gamma = self.cfg.ppo.gamma as f32;
        let mut batch = PpoBatch::default();
        let mut steps: Vec<&RlStep> = Vec::new();
        let mut report = RlIterationReport {
            iteration: self.iteration,
            epoch: self.iteration / self.cfg.iterations_per_epoch.max(1) as u64,
            ..RlIterationReport::default()
        };
        for ep in &rollouts {
            let rewards: Vec<f32> = ep.steps.iter().map(|s| s.reward.total as f32).collect();
            batch
                .returns
                .extend(discounted_returns(&rewards, gamma, 0.0));
            for s in &ep.steps {
                batch.log_probs.push(s.log_prob);
                batch.values.push(s.value);
                steps.push(s);
                let r = s.reward;
                for (c, v) in report.components.iter_mut().zip([
                    r.visitation,
                    r.exploration,
                    r.stop,
                    r.step,
                    r.action,
                    r.off_path,
                ]) {
                    *c += v;
                }
            }
            report.mean_return += ep.total_reward();
            report.mean_steps += ep.steps.len() as f64;
            report.stopped += f64::from(u8::from(ep.stopped));
            report.left_path += f64::from(u8::from(ep.left_path));
        }
        report.success = flown.iter().filter(|e| e.summary().success).count() as f64;
        let k = rollouts.len().max(1) as f64;
        for v in [
            &mut report.mean_return,
            &mut report.mean_steps,
            &mut report.stopped,
            &mut report.left_path,
            &mut report.success,
        ] {
            *v /= k;
        }
        report.components.iter_mut().for_each(|c| *c /= k);

        let ad = self.device.clone().autodiff();
        let net = self.net.clone();
        let (net, stats) = self.ppo.update(net, &batch, report.epoch, |m, idx| {
            let chosen: Vec<&RlStep> = idx.iter().map(|&i| steps[i]).collect();
            Ok(evaluate_steps(m, &chosen, &ad))
        })?;
        self.net = net;
        report.ppo = stats;
        self.iteration += 1;
        Ok((report, rollouts))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pvn::stage1::Stage1Config;
    use crate::rl::ppo::PpoConfig;
    use crate::seeded_init::seeded;
    use crate::text::Vocabulary;

    fn untrained() -> Pvn2Networks {
        let device = Device::flex();
        let cfg = Stage1Config::default();
        let vocab = Vocabulary::build(["go to the tree and stop"], 1);
        Pvn2Networks {
            stage1: seeded(&device, 21, |d| cfg.init(vocab.len(), d)),
            cfg,
            control: seeded(&device, 22, ControlNet::new),
            vocab,
            grounder: None,
        }
    }

    fn two_iterations(
        nets: &Pvn2Networks,
    ) -> Result<(Vec<RlIterationReport>, RlLearner), LearnError> {
        let device = Device::flex();
        let rl = RlLearnerConfig {
            rollouts: 4,
            ppo: PpoConfig {
                minibatches: 2,
                ..PpoConfig::default()
            },
            ..RlLearnerConfig::default()
        };
        let mut learner = RlLearner::new(rl, nets.control.clone(), &device, 5)?;
        let mut renderer = Renderer::new().map_err(|e| LearnError::Sim(e.to_string()))?;
        let vision = VisionConfig::default();
        let mut reports = Vec::new();
        for _ in 0..2 {
            let (r, eps) = learner.iteration(&mut renderer, nets, &vision, true)?;
            assert_eq!(eps.len(), 4);
            for e in &eps {
                let visited = e.visited.as_ref().map_or(0, |v| v.steps.len());
                assert_eq!(visited, e.steps.len(), "one recorded state per decision");
            }
            let steps: usize = eps.iter().map(|e| e.steps.len()).sum();
            assert!((r.mean_steps - steps as f64 / 4.0).abs() < 1e-12);
            let total: f64 = r.components.iter().sum();
            assert!((total - r.mean_return).abs() < 1e-9, "{r:?}");
            reports.push(r);
        }
        Ok((reports, learner))
    }

    /// Two PPO iterations on Stage 2 (untrained networks: the plumbing, not the learning,
    /// which the toy task in `rl::ppo` shows): the reports add up, every update takes its
    /// minibatches and changes the weights, and the same seeds give the same reports.
    #[test]
    fn iterations_update_stage2_and_are_deterministic() -> Result<(), LearnError> {
        let nets = untrained();
        let (a, learner) = two_iterations(&nets)?;
        assert_eq!(learner.iterations(), 2);
        assert_eq!((a[0].iteration, a[1].iteration), (0, 1));
        for r in &a {
            assert!(
                r.ppo.minibatches >= 1 && r.ppo.approx_kl.is_finite(),
                "{r:?}"
            );
            assert!(r.ppo.grad_norm > 0.0);
        }
        let before = crate::tensors::to_vec(nets.control.value(&probe()))?;
        let after = crate::tensors::to_vec(learner.control().value(&probe()))?;
        assert_ne!(before, after, "PPO left Stage 2 unchanged");
        let (b, _) = two_iterations(&nets)?;
        assert_eq!(a, b);
        Ok(())
    }

    /// A saved learner loads back with the same weights and PPO state, and its next
    /// iteration is the one the original would have flown.
    #[test]
    fn a_saved_learner_continues_where_it_stopped() -> Result<(), LearnError> {
        let nets = untrained();
        let (_, mut learner) = two_iterations(&nets)?;
        let dir = std::env::temp_dir().join(format!("aviary-rl-save-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        learner.save(&dir)?;
        let device = Device::flex();
        let mut back = RlLearner::load(learner.cfg.clone(), &dir, &device, 5)?;
        assert_eq!(back.iterations(), 2);
        assert_eq!(back.ppo_state()?.updates, learner.ppo_state()?.updates);
        let v = |l: &RlLearner| crate::tensors::to_vec(l.control().value(&probe()));
        assert!(v(&back)? == v(&learner)?, "the weights changed");
        // The third iteration, from the original and from the loaded copy: Adam's moments
        // came back too, or the updates would differ.
        let mut renderer = Renderer::new().map_err(|e| LearnError::Sim(e.to_string()))?;
        let vision = VisionConfig::default();
        let (a, _) = learner.iteration(&mut renderer, &nets, &vision, false)?;
        let (b, _) = back.iteration(&mut renderer, &nets, &vision, false)?;
        assert_eq!(a, b);
        assert!(v(&back)? == v(&learner)?, "the third update differs");
        let _ = std::fs::remove_dir_all(&dir);
        Ok(())
    }

    /// A fixed Stage 2 input.
    fn probe() -> crate::pvn::control::ControlInput {
        let device = Device::flex();
        let step = RlStep {
            t: 0.0,
            visitation: (0..512).map(|i| (i % 7) as f32 / 7.0).collect(),
            structure: vec![0.5; 512],
            outside: [0.1, 0.2],
            action: [0.0; 3],
            log_prob: 0.0,
            value: 0.0,
            reward: Default::default(),
        };
        super::super::rollout::control_input(&[&step], &device)
    }
}
