//! Proximal policy optimisation (clipped surrogate), with drif's settings as defaults
//! (`../shared/REFERENCE.md` A2): clip 0.1, one pass over each iteration's rollouts in 8
//! minibatches, normalised advantages, a clipped value loss (0.1) with coefficient 1.0, Adam
//! (lr 2.5e-4, eps 1e-5), the global gradient norm clipped to 1.0, plain discounted returns
//! with gamma 0.99, and an entropy bonus of 1e-3 that drops to 1e-4 after RL epoch 200.
//!
//! The algorithm knows nothing of the network: the caller stores each step's action
//! log-probability, value estimate and return ([`PpoBatch`]) and gives [`Ppo::update`] a
//! function that re-evaluates a minibatch of those steps under the current weights.

use aviary_proto::FieldError;
use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use rand::RngExt;
use serde::{Deserialize, Serialize};

use crate::LearnError;

/// PPO's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
#[schema(default)]
pub struct PpoConfig {
    /// Clip range of the probability ratio (`1 +- clip`).
    #[schema(exclusive_minimum = 0)]
    pub clip: f64,
    /// Passes over each iteration's rollouts.
    #[schema(minimum = 1)]
    pub epochs: usize,
    /// Minibatches per pass (each step lands in exactly one).
    #[schema(minimum = 1)]
    pub minibatches: usize,
    /// Normalise advantages to zero mean and unit deviation within each minibatch.
    pub normalise_advantages: bool,
    /// Clip range of the value estimate around its rollout-time value (0: no clipping).
    #[schema(minimum = 0)]
    pub value_clip: f64,
    /// Weight of the value loss.
    #[schema(minimum = 0)]
    pub value_coef: f64,
    /// Adam's learning rate.
    #[schema(exclusive_minimum = 0)]
    pub learning_rate: f64,
    /// Adam's epsilon.
    #[schema(exclusive_minimum = 0)]
    pub adam_epsilon: f64,
    /// Largest global gradient norm; larger gradients are scaled down to it (0: no clipping).
    #[schema(minimum = 0)]
    pub max_grad_norm: f64,
    /// Discount factor of the returns.
    #[schema(minimum = 0, maximum = 1)]
    pub gamma: f64,
    /// Entropy bonus weight up to RL epoch `entropy_drop_epoch`.
    #[schema(minimum = 0)]
    pub entropy_coef: f64,
    /// Entropy bonus weight from RL epoch `entropy_drop_epoch` on.
    #[schema(minimum = 0)]
    pub entropy_coef_late: f64,
    /// RL epoch at which the entropy weight drops.
    pub entropy_drop_epoch: u64,
}

impl Default for PpoConfig {
    fn default() -> Self {
        Self {
            clip: 0.1,
            epochs: 1,
            minibatches: 8,
            normalise_advantages: true,
            value_clip: 0.1,
            value_coef: 1.0,
            learning_rate: 2.5e-4,
            adam_epsilon: 1e-5,
            max_grad_norm: 1.0,
            gamma: 0.99,
            entropy_coef: 1e-3,
            entropy_coef_late: 1e-4,
            entropy_drop_epoch: 200,
        }
    }
}

impl PpoConfig {
    /// Checks every field; errors name it as `ppo.<field>`.
    pub fn validate(&self) -> Result<(), FieldError> {
        let positive = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(FieldError::new(
                    format!("ppo.{name}"),
                    "must be a positive number",
                ))
            }
        };
        let non_negative = |name: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(FieldError::new(
                    format!("ppo.{name}"),
                    "must be zero or positive",
                ))
            }
        };
        positive("clip", self.clip)?;
        positive("learning_rate", self.learning_rate)?;
        positive("adam_epsilon", self.adam_epsilon)?;
        non_negative("value_clip", self.value_clip)?;
        non_negative("value_coef", self.value_coef)?;
        non_negative("max_grad_norm", self.max_grad_norm)?;
        non_negative("entropy_coef", self.entropy_coef)?;
        non_negative("entropy_coef_late", self.entropy_coef_late)?;
        if self.epochs == 0 {
            return Err(FieldError::new("ppo.epochs", "must be at least 1"));
        }
        if self.minibatches == 0 {
            return Err(FieldError::new("ppo.minibatches", "must be at least 1"));
        }
        if !(0.0..=1.0).contains(&self.gamma) {
            return Err(FieldError::new("ppo.gamma", "must be within [0, 1]"));
        }
        Ok(())
    }

    /// The entropy weight at RL epoch `epoch`.
    pub fn entropy_coef_at(&self, epoch: u64) -> f64 {
        if epoch < self.entropy_drop_epoch {
            self.entropy_coef
        } else {
            self.entropy_coef_late
        }
    }
}

/// One iteration's rollouts, one entry per step, as the policy saw them when it acted.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PpoBatch {
    /// Log-probability of the action taken (summed over the action's components).
    pub log_probs: Vec<f32>,
    /// The value estimate of the state.
    pub values: Vec<f32>,
    /// The discounted return from the state ([`super::returns::discounted_returns`]).
    pub returns: Vec<f32>,
}

impl PpoBatch {
    /// Steps in the batch.
    pub fn len(&self) -> usize {
        self.returns.len()
    }

    /// Whether the batch has no step.
    pub fn is_empty(&self) -> bool {
        self.returns.is_empty()
    }
}

/// The current weights' view of a minibatch of steps, each `[m]` in the order of the indices
/// asked for.
#[derive(Debug, Clone)]
pub struct Evaluation {
    /// Log-probability of the stored action.
    pub log_prob: Tensor<1>,
    /// Entropy of the action distribution, nats.
    pub entropy: Tensor<1>,
    /// Value estimate of the state.
    pub value: Tensor<1>,
}

/// Means over an update's minibatches.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct PpoStats {
    /// Clipped surrogate loss (negated objective).
    pub policy_loss: f64,
    /// Value loss (half the clipped squared error).
    pub value_loss: f64,
    /// Mean entropy of the action distributions, nats.
    pub entropy: f64,
    /// Approximate KL divergence of the new policy from the rollout one (`(r - 1) - ln r`).
    pub approx_kl: f64,
    /// Fraction of steps whose probability ratio left the clip range.
    pub clip_fraction: f64,
    /// Global gradient norm before clipping.
    pub grad_norm: f64,
    /// Minibatches (optimizer steps) in the update.
    pub minibatches: usize,
}

/// A PPO learner's resumable state ([`Ppo::state`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PpoState {
    /// Updates done.
    pub updates: u64,
    /// Adam's state, burnpack bytes.
    pub optimizer: Vec<u8>,
}

/// A PPO learner's optimiser state and counters.
pub struct Ppo {
    cfg: PpoConfig,
    optim: ModuleOptimizer,
    seed: u64,
    updates: u64,
}

impl std::fmt::Debug for Ppo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ppo")
            .field("cfg", &self.cfg)
            .field("seed", &self.seed)
            .field("updates", &self.updates)
            .finish_non_exhaustive()
    }
}

/// Sums the squares of every float parameter's gradient.
struct SquaredNorm<'a> {
    grads: &'a GradientsParams,
    sum: f64,
}

impl ModuleVisitor for SquaredNorm<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.get::<D>(param.id) {
            let s: f32 = g.powi_scalar(2).sum().into_scalar();
            self.sum += f64::from(s);
        }
    }
}

/// Multiplies every float parameter's gradient by `factor`.
struct Scale<'a> {
    grads: &'a mut GradientsParams,
    factor: f32,
}

impl ModuleVisitor for Scale<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.remove::<D>(param.id) {
            self.grads.register(param.id, g.mul_scalar(self.factor));
        }
    }
}

/// Scales `grads` so their global norm is at most `max_norm` (0: unchanged); returns the
/// norm before scaling.
pub fn clip_global_norm<M: Module>(model: &M, grads: &mut GradientsParams, max_norm: f64) -> f64 {
    let mut norm = SquaredNorm { grads, sum: 0.0 };
    model.visit(&mut norm);
    let total = norm.sum.sqrt();
    if max_norm > 0.0 && total > max_norm {
        let mut scale = Scale {
            grads,
            factor: (max_norm / (total + 1e-6)) as f32,
        };
        model.visit(&mut scale);
    }
    total
}

fn column(v: Vec<f32>, device: &Device) -> Tensor<1> {
    let n = v.len();
    Tensor::from_data(TensorData::new(v, [n]), device)
}

fn host(t: Tensor<1>) -> Result<Vec<f32>, LearnError> {
    crate::tensors::to_vec(t)
}

impl Ppo {
    /// A learner with fresh Adam state; `seed` fixes the minibatch shuffles.
    pub fn new(cfg: PpoConfig, seed: u64) -> Result<Self, LearnError> {
        cfg.validate()?;
        let optim = AdamConfig::new()
            .with_epsilon(cfg.adam_epsilon as f32)
            .init();
        Ok(Self {
            cfg,
            optim,
            seed,
            updates: 0,
        })
    }

    /// The settings.
    pub fn config(&self) -> &PpoConfig {
        &self.cfg
    }

    /// Updates done so far.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// What a checkpoint needs to continue this learner exactly: the update count (which
    /// seeds the next shuffles) and Adam's moments (burnpack bytes, keyed by parameter id,
    /// so the model must be restored with its ids).
    pub fn state(&self) -> Result<PpoState, LearnError> {
        let optimizer = self
            .optim
            .to_record()
            .into_bytes()
            .map(|b| b.to_vec())
            .map_err(|e| LearnError::Checkpoint {
                path: "ppo optimizer state".into(),
                problem: format!("{e:?}"),
            })?;
        Ok(PpoState {
            updates: self.updates,
            optimizer,
        })
    }

    /// A learner that continues from `state` (see [`Ppo::state`]).
    pub fn resume(cfg: PpoConfig, seed: u64, state: PpoState) -> Result<Self, LearnError> {
        let mut ppo = Self::new(cfg, seed)?;
        let record = burn::optim::OptimizerRecord::from_bytes(burn::tensor::Bytes::from_bytes_vec(
            state.optimizer,
        ))
        .map_err(|e| LearnError::Checkpoint {
            path: "ppo optimizer state".into(),
            problem: format!("{e:?}"),
        })?;
        ppo.optim = ppo.optim.load_record(record);
        ppo.updates = state.updates;
        Ok(ppo)
    }

    /// One PPO update of `model` on `batch` at RL epoch `epoch` (which sets the entropy
    /// weight): `cfg.epochs` passes, each over a fresh seeded shuffle in `cfg.minibatches`
    /// minibatches; `evaluate(model, indices)` re-evaluates the steps `indices` of `batch`.
    pub fn update<M: Module>(
        &mut self,
        mut model: M,
        batch: &PpoBatch,
        epoch: u64,
        evaluate: impl Fn(&M, &[usize]) -> Result<Evaluation, LearnError>,
    ) -> Result<(M, PpoStats), LearnError> {
        let n = batch.len();
        if batch.log_probs.len() != n || batch.values.len() != n {
            return Err(LearnError::Invalid(FieldError::new(
                "ppo batch",
                format!(
                    "{} log-probabilities, {} values and {} returns differ in length",
                    batch.log_probs.len(),
                    batch.values.len(),
                    n
                ),
            )));
        }
        let mut stats = PpoStats::default();
        if n == 0 {
            return Ok((model, stats));
        }
        let cfg = self.cfg.clone();
        let ent_coef = cfg.entropy_coef_at(epoch);
        let size = n.div_ceil(cfg.minibatches.min(n));
        let mut rng = aviary_sim::rng::stream(self.seed.wrapping_add(self.updates), 404);
        for _ in 0..cfg.epochs {
            let mut order: Vec<usize> = (0..n).collect();
            for i in (1..n).rev() {
                order.swap(i, rng.random_range(0..=i));
            }
            for idx in order.chunks(size) {
                let eval = evaluate(&model, idx)?;
                let device = eval.log_prob.device();
                let pick = |v: &[f32]| idx.iter().map(|&i| v[i]).collect::<Vec<f32>>();
                let mut adv: Vec<f32> = idx
                    .iter()
                    .map(|&i| batch.returns[i] - batch.values[i])
                    .collect();
                if cfg.normalise_advantages {
                    super::returns::normalise(&mut adv);
                }
                let old_lp = column(pick(&batch.log_probs), &device);
                let old_v = column(pick(&batch.values), &device);
                let ret = column(pick(&batch.returns), &device);
                let adv = column(adv, &device);

                let log_ratio = eval.log_prob.clone() - old_lp;
                let ratio = log_ratio.clone().exp();
                let clip = cfg.clip as f32;
                let surrogate = (ratio.clone() * adv.clone())
                    .min_pair(ratio.clone().clamp(1.0 - clip, 1.0 + clip) * adv);
                let policy_loss = surrogate.mean().neg();
                let v = eval.value;
                let err = (v.clone() - ret.clone()).powi_scalar(2);
                let value_loss = if cfg.value_clip > 0.0 {
                    let vc = cfg.value_clip as f32;
                    let clipped = old_v.clone() + (v - old_v).clamp(-vc, vc);
                    err.max_pair((clipped - ret).powi_scalar(2))
                } else {
                    err
                }
                .mean()
                .mul_scalar(0.5);
                let entropy = eval.entropy.mean();
                let loss = policy_loss.clone()
                    + value_loss.clone().mul_scalar(cfg.value_coef as f32)
                    - entropy.clone().mul_scalar(ent_coef as f32);

                let r = host(ratio.clone().detach())?;
                let lr_host = host(log_ratio.detach())?;
                let m = r.len().max(1) as f64;
                stats.approx_kl += r
                    .iter()
                    .zip(&lr_host)
                    .map(|(r, l)| f64::from(r - 1.0 - l))
                    .sum::<f64>()
                    / m;
                stats.clip_fraction +=
                    r.iter().filter(|r| (*r - 1.0).abs() > clip).count() as f64 / m;
                stats.policy_loss += f64::from(policy_loss.detach().into_scalar::<f32>());
                stats.value_loss += f64::from(value_loss.detach().into_scalar::<f32>());
                stats.entropy += f64::from(entropy.detach().into_scalar::<f32>());

                let mut grads = GradientsParams::from_grads(loss.backward(), &model);
                stats.grad_norm += clip_global_norm(&model, &mut grads, cfg.max_grad_norm);
                model = self.optim.step(cfg.learning_rate, model, grads);
                stats.minibatches += 1;
            }
        }
        self.updates += 1;
        let k = stats.minibatches.max(1) as f64;
        for v in [
            &mut stats.policy_loss,
            &mut stats.value_loss,
            &mut stats.entropy,
            &mut stats.approx_kl,
            &mut stats.clip_fraction,
            &mut stats.grad_norm,
        ] {
            *v /= k;
        }
        Ok((model, stats))
    }
}

#[cfg(test)]
mod tests {
    use burn::nn::{Linear, LinearConfig};
    use burn::tensor::activation::tanh;

    use super::super::distributions::{normal_entropy, normal_log_prob, sample_normal};
    use super::super::returns::discounted_returns;
    use super::*;
    use crate::seeded_init::seeded;

    /// A point on a line that a bounded velocity command moves: `x += 0.25 clip(a, -1, 1)`
    /// per step, reward `-|x|` after the step, 16 steps from `x0` uniform in [-1, 1]. The
    /// untrained policy scores -4.8 to -10.7 per episode (seeds 5-8); flying straight to 0
    /// and staying there scores about -0.4.
    const STEPS: usize = 16;
    const GAIN: f32 = 0.25;

    fn step(x: f32, a: f32) -> (f32, f32) {
        let x = x + GAIN * a.clamp(-1.0, 1.0);
        (x, -x.abs())
    }

    /// A Gaussian policy (tanh MLP mean, state-independent log-std) and a separate value MLP.
    #[derive(Module, Debug)]
    struct ActorCritic {
        pi1: Linear,
        pi2: Linear,
        log_std: Param<Tensor<1>>,
        v1: Linear,
        v2: Linear,
    }

    impl ActorCritic {
        fn new(device: &Device) -> Self {
            Self {
                pi1: LinearConfig::new(1, 32).init(device),
                pi2: LinearConfig::new(32, 1).init(device),
                log_std: Param::from_tensor(Tensor::from_data(
                    TensorData::new(vec![-0.5f32], [1]),
                    device,
                )),
                v1: LinearConfig::new(1, 32).init(device),
                v2: LinearConfig::new(32, 1).init(device),
            }
        }

        /// Mean, standard deviation and value of each state `[b]`.
        fn forward(&self, x: &[f32], device: &Device) -> (Tensor<1>, Tensor<1>, Tensor<1>) {
            let b = x.len();
            let obs = Tensor::<2>::from_data(TensorData::new(x.to_vec(), [b, 1]), device);
            let mean = self
                .pi2
                .forward(tanh(self.pi1.forward(obs.clone())))
                .reshape([b]);
            let std = self.log_std.val().exp().expand([b]);
            let value = self.v2.forward(tanh(self.v1.forward(obs))).reshape([b]);
            (mean, std, value)
        }
    }

    /// One PPO iteration: 32 episodes rolled out in lockstep (one batched forward per time
    /// step), then an update.
    fn train_iteration(
        net: ActorCritic,
        ppo: &mut Ppo,
        rng: &mut aviary_sim::rng::SimRng,
        iteration: u64,
        device: &Device,
    ) -> Result<(ActorCritic, PpoStats), LearnError> {
        let episodes = 32;
        let gamma = ppo.config().gamma as f32;
        let mut x: Vec<f32> = (0..episodes)
            .map(|_| rng.random::<f32>() * 2.0 - 1.0)
            .collect();
        let (mut obs, mut acts, mut lps, mut vals) = (vec![], vec![], vec![], vec![]);
        let mut rewards: Vec<Vec<f32>> = vec![Vec::new(); episodes];
        for _ in 0..STEPS {
            let (mean, std, value) = net.forward(&x, device);
            let (m, s) = (host(mean.clone())?, host(std.clone())?);
            let a: Vec<f32> = m
                .iter()
                .zip(&s)
                .map(|(m, s)| sample_normal(rng, *m, *s))
                .collect();
            let lp = normal_log_prob(column(a.clone(), device), mean, std);
            obs.push(x.clone());
            lps.push(host(lp)?);
            vals.push(host(value)?);
            for (e, xi) in x.iter_mut().enumerate() {
                let (nx, r) = step(*xi, a[e]);
                *xi = nx;
                rewards[e].push(r);
            }
            acts.push(a);
        }
        // Flatten episode-major: step index = e * STEPS + t.
        let mut batch = PpoBatch::default();
        let (mut flat_obs, mut flat_act) = (vec![], vec![]);
        for (e, r) in rewards.iter().enumerate() {
            batch.returns.extend(discounted_returns(r, gamma, 0.0));
            for t in 0..STEPS {
                batch.log_probs.push(lps[t][e]);
                batch.values.push(vals[t][e]);
                flat_obs.push(obs[t][e]);
                flat_act.push(acts[t][e]);
            }
        }
        ppo.update(net, &batch, iteration, |m: &ActorCritic, idx| {
            let xs: Vec<f32> = idx.iter().map(|&i| flat_obs[i]).collect();
            let a: Vec<f32> = idx.iter().map(|&i| flat_act[i]).collect();
            let (mean, std, value) = m.forward(&xs, device);
            Ok(Evaluation {
                log_prob: normal_log_prob(column(a, device), mean, std.clone()),
                entropy: normal_entropy(std),
                value,
            })
        })
    }

    fn toy_config() -> PpoConfig {
        PpoConfig {
            epochs: 4,
            learning_rate: 3e-3,
            entropy_coef: 0.0,
            entropy_coef_late: 0.0,
            ..PpoConfig::default()
        }
    }

    /// All weights of a module in visiting order, as bits (for exact comparisons).
    fn weights(net: &ActorCritic) -> Result<Vec<u32>, LearnError> {
        struct Collect(Vec<Tensor<1>>);
        impl ModuleVisitor for Collect {
            fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
                let t = param.val();
                let n = t.shape().num_elements();
                self.0.push(t.reshape([n]));
            }
        }
        let mut c = Collect(Vec::new());
        net.visit(&mut c);
        let mut out = Vec::new();
        for t in c.0 {
            out.extend(host(t)?.iter().map(|v| v.to_bits()));
        }
        Ok(out)
    }

    /// The same seeds give the same weights bit for bit; a learner resumed from its state
    /// after two updates continues exactly like the one that kept running.
    #[test]
    fn updates_are_deterministic_and_resume_exactly() -> Result<(), LearnError> {
        let device = Device::flex().autodiff();
        let run =
            |iterations: u64| -> Result<(ActorCritic, Ppo, aviary_sim::rng::SimRng), LearnError> {
                let mut net = seeded(&device, 9, ActorCritic::new);
                let mut ppo = Ppo::new(toy_config(), 4)?;
                let mut rng = aviary_sim::rng::stream(2, 9);
                for it in 0..iterations {
                    net = train_iteration(net, &mut ppo, &mut rng, it, &device)?.0;
                }
                Ok((net, ppo, rng))
            };
        let (a, ppo_a, _) = run(3)?;
        let (b, _, _) = run(3)?;
        assert_eq!(weights(&a)?, weights(&b)?);

        let (net, ppo, mut rng) = run(2)?;
        let state = ppo.state()?;
        assert_eq!(state.updates, 2);
        let mut resumed = Ppo::resume(toy_config(), 4, state)?;
        let c = train_iteration(net, &mut resumed, &mut rng, 2, &device)?.0;
        assert_eq!(weights(&c)?, weights(&a)?);
        assert_eq!(resumed.updates(), ppo_a.updates());
        Ok(())
    }

    /// Total reward of flying the policy's means from each start.
    fn greedy_return(
        net: &ActorCritic,
        starts: &[f32],
        device: &Device,
    ) -> Result<f32, LearnError> {
        let mut x = starts.to_vec();
        let mut total = 0.0;
        for _ in 0..STEPS {
            let mean = host(net.forward(&x, device).0)?;
            for (xi, a) in x.iter_mut().zip(mean) {
                let (nx, r) = step(*xi, a);
                *xi = nx;
                total += r;
            }
        }
        Ok(total / starts.len() as f32)
    }

    /// PPO with drif's clipping, value clipping, advantage normalisation and gradient-norm
    /// clipping learns the toy task: the greedy return goes from -4.8 (untrained) to above
    /// -1.0 (the optimum is about -0.4) in 60 iterations of 32 episodes (-0.5 to -0.9 over
    /// four seeds at 40 iterations).
    #[test]
    fn ppo_learns_to_fly_a_point_to_the_origin() -> Result<(), LearnError> {
        let device = Device::flex().autodiff();
        let mut net = seeded(&device, 5, ActorCritic::new);
        let mut ppo = Ppo::new(toy_config(), 1)?;
        let mut rng = aviary_sim::rng::stream(3, 9);
        let test_starts: Vec<f32> = (0..32)
            .map(|i| -1.0 + 2.0 * (i as f32 + 0.5) / 32.0)
            .collect();
        let before = greedy_return(&net, &test_starts, &device)?;
        let mut last = PpoStats::default();
        for iteration in 0..60u64 {
            let (next, stats) = train_iteration(net, &mut ppo, &mut rng, iteration, &device)?;
            net = next;
            last = stats;
        }
        let after = greedy_return(&net, &test_starts, &device)?;
        assert!(before < -3.0, "untrained greedy return {before}");
        eprintln!("greedy return {before:.3} -> {after:.3}");
        assert!(
            after > -1.0,
            "greedy return {before:.2} -> {after:.2}, last update {last:?}"
        );
        assert_eq!(last.minibatches, 4 * 8);
        assert!(last.approx_kl.is_finite() && last.clip_fraction <= 1.0);
        Ok(())
    }

    /// A tiny module whose gradient is known: loss = 3 w0 + 4 w1 gives gradient (3, 4),
    /// global norm 5; clipping to 1 scales it to (0.6, 0.8).
    #[test]
    fn global_norm_clipping_scales_every_gradient_by_one_factor() -> Result<(), LearnError> {
        #[derive(Module, Debug)]
        struct Two {
            a: Param<Tensor<1>>,
            b: Param<Tensor<1>>,
        }
        let device = Device::flex().autodiff();
        let p =
            |v: f32| Param::from_tensor(Tensor::from_data(TensorData::new(vec![v], [1]), &device));
        let m = Two {
            a: p(1.0),
            b: p(-2.0),
        };
        let loss = m.a.val().mul_scalar(3.0) + m.b.val().mul_scalar(4.0);
        let mut grads = GradientsParams::from_grads(loss.sum().backward(), &m);
        let norm = clip_global_norm(&m, &mut grads, 1.0);
        assert!((norm - 5.0).abs() < 1e-5);
        let ga = host(
            grads
                .get::<1>(m.a.id)
                .ok_or(LearnError::Sim("no gradient".into()))?,
        )?;
        let gb = host(
            grads
                .get::<1>(m.b.id)
                .ok_or(LearnError::Sim("no gradient".into()))?,
        )?;
        assert!(
            (ga[0] - 0.6).abs() < 1e-5 && (gb[0] - 0.8).abs() < 1e-5,
            "{ga:?} {gb:?}"
        );
        Ok(())
    }

    #[test]
    fn bad_settings_are_refused_naming_the_field() {
        let bad = PpoConfig {
            minibatches: 0,
            ..PpoConfig::default()
        };
        assert_eq!(
            bad.validate().map_err(|e| e.field),
            Err("ppo.minibatches".to_string())
        );
        let bad = PpoConfig {
            gamma: 1.5,
            ..PpoConfig::default()
        };
        assert_eq!(
            bad.validate().map_err(|e| e.field),
            Err("ppo.gamma".to_string())
        );
        assert_eq!(PpoConfig::default().entropy_coef_at(199), 1e-3);
        assert_eq!(PpoConfig::default().entropy_coef_at(200), 1e-4);
    }
}
