//! PVN2's Stage 2, the control network (REFERENCE.md A2): from the predicted visitation
//! distributions in the drone's frame to a flying action. Inputs: the centre 16 x 16 crop of
//! the egocentric trajectory and goal distributions; a 2-channel structure map (unobserved
//! = 1 - coverage, outside the world) pooled to 16 x 16; a 32-d observability context (fixed
//! random vectors mixed by P(goal outside) and P(visit outside)). Each map branch is a 3x3
//! stride-2 conv (2 -> 4), LeakyReLU and instance norm; an MLP (544 -> 32, then input and
//! hidden 576 -> 32) feeds the heads: forward speed and yaw rate ~ Normal(mean, softplus(s)),
//! stop ~ Bernoulli(logit). The value function is a separate copy of the body with a scalar
//! head (trained by the reinforcement learner). Actions are normalised: forward speed is the
//! output x 0.7 m/s, clipped to [0, 0.7]; yaw rate is clipped to [-1, 1] rad/s.

use aviary_proto::VelocityCommand;
use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{InstanceNorm, InstanceNormConfig, Linear, LinearConfig, PaddingConfig2d};
use burn::tensor::activation::{log_sigmoid, sigmoid, softmax, softplus};
use burn::tensor::module::adaptive_avg_pool2d;
use burn::tensor::{Device, Tensor, TensorData};

use crate::layers::{conv2d_leaky_relu, instance_norm};
use crate::lingunet::VisitationLogits;
use crate::ops::leaky_relu;
use crate::tensors::to_vec;

const SLOPE: f32 = 0.01;
/// Side of the visitation crop and of the pooled structure map, cells.
pub const CROP: usize = 16;
/// Size of the observability context.
pub const CONTEXT: usize = 32;
/// Forward speed of a normalised output of 1, m/s (drif's arena limit).
pub const SPEED_SCALE: f64 = 0.7;

/// Stage 2's inputs for a batch.
#[derive(Debug, Clone)]
pub struct ControlInput {
    /// Trajectory and goal probabilities of the centre crop, `[b, 2, 16, 16]`.
    pub visitation: Tensor<4>,
    /// Unobserved and outside-the-world maps pooled to `[b, 2, 16, 16]`.
    pub structure: Tensor<4>,
    /// P(visit outside) and P(goal outside), `[b, 2]`.
    pub outside: Tensor<2>,
}

impl ControlInput {
    /// The inputs from Stage 1's `logits` over egocentric maps of `cells x cells`, with each
    /// sample's egocentric `coverage` and `inside` maps (`[b, cells, cells]`, 0..1).
    pub fn from_stage1(
        logits: &VisitationLogits,
        coverage: Tensor<3>,
        inside: Tensor<3>,
        cells: usize,
    ) -> Self {
        let probs = |l: &Tensor<2>| softmax(l.clone(), 1);
        let (pt, pg) = (probs(&logits.trajectory), probs(&logits.goal));
        Self::from_distributions(pt, pg, coverage, inside, cells)
    }

    /// The inputs from trajectory and goal distributions `[b, cells^2 + 1]` (probabilities,
    /// the outside outcome last): Stage 1's predictions, or the oracle's labels for
    /// behaviour cloning (PVN2-BC).
    pub fn from_distributions(
        pt: Tensor<2>,
        pg: Tensor<2>,
        coverage: Tensor<3>,
        inside: Tensor<3>,
        cells: usize,
    ) -> Self {
        let b = pt.dims()[0];
        let n2 = cells * cells;
        let map = |p: &Tensor<2>| p.clone().narrow(1, 0, n2).reshape([b, 1, cells, cells]);
        let lo = cells.saturating_sub(CROP) / 2;
        let crop = |m: Tensor<4>| {
            m.narrow(2, lo, CROP.min(cells))
                .narrow(3, lo, CROP.min(cells))
        };
        let visitation = Tensor::cat(vec![crop(map(&pt)), crop(map(&pg))], 1);
        let structure = Tensor::cat(
            vec![
                coverage.neg().add_scalar(1.0).reshape([b, 1, cells, cells]),
                inside.neg().add_scalar(1.0).reshape([b, 1, cells, cells]),
            ],
            1,
        );
        let structure = adaptive_avg_pool2d(structure, [CROP, CROP]);
        let outside = Tensor::cat(vec![pt.narrow(1, n2, 1), pg.narrow(1, n2, 1)], 1);
        Self {
            visitation,
            structure,
            outside,
        }
    }
}

/// The action distribution of a batch (normalised units, see the module docs).
#[derive(Debug, Clone)]
pub struct ActionDistribution {
    /// Mean forward speed, `[b]`.
    pub v_mean: Tensor<1>,
    /// Its standard deviation, `[b]`.
    pub v_std: Tensor<1>,
    /// Mean yaw rate, `[b]`.
    pub w_mean: Tensor<1>,
    /// Its standard deviation, `[b]`.
    pub w_std: Tensor<1>,
    /// Logit of stopping, `[b]`.
    pub stop_logit: Tensor<1>,
}

/// One map branch and the MLP of the body.
#[derive(Module, Debug)]
pub struct ControlBody {
    visit_conv: Conv2d,
    visit_norm: InstanceNorm,
    structure_conv: Conv2d,
    structure_norm: InstanceNorm,
    fc1: Linear,
    fc2: Linear,
}

fn branch_conv(device: &Device) -> Conv2d {
    Conv2dConfig::new([2, 4], [3, 3])
        .with_stride([2, 2])
        .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
        .init(device)
}

impl ControlBody {
    fn new(device: &Device) -> Self {
        let features = 2 * 4 * (CROP / 2) * (CROP / 2) + CONTEXT;
        Self {
            visit_conv: branch_conv(device),
            visit_norm: InstanceNormConfig::new(4).init(device),
            structure_conv: branch_conv(device),
            structure_norm: InstanceNormConfig::new(4).init(device),
            fc1: LinearConfig::new(features, 32).init(device),
            fc2: LinearConfig::new(features + 32, 32).init(device),
        }
    }

    fn forward(&self, x: &ControlInput) -> Tensor<2> {
        let b = x.visitation.dims()[0];
        let device = x.visitation.device();
        let branch = |conv: &Conv2d, norm: &InstanceNorm, m: Tensor<4>| {
            instance_norm(norm, conv2d_leaky_relu(conv, m, SLOPE))
                .reshape([b, 4 * (CROP / 2) * (CROP / 2)])
        };
        let v = branch(&self.visit_conv, &self.visit_norm, x.visitation.clone());
        let s = branch(
            &self.structure_conv,
            &self.structure_norm,
            x.structure.clone(),
        );
        let ctx = x.outside.clone().matmul(context_vectors(&device));
        let input = Tensor::cat(vec![v, s, ctx], 1);
        let h = leaky_relu(self.fc1.forward(input.clone()), SLOPE);
        leaky_relu(self.fc2.forward(Tensor::cat(vec![input, h], 1)), SLOPE)
    }
}

/// The two fixed observability vectors `[2, 32]` (rows: visit outside, goal outside), the same
/// on every run: a deterministic pseudo-random pattern in [-1, 1].
fn context_vectors(device: &Device) -> Tensor<2> {
    let v: Vec<f32> = (0..2 * CONTEXT)
        .map(|i| ((i as f64 * 12.9898 + 4.1414).sin() * 43_758.545_3).fract() as f32 * 2.0 - 1.0)
        .collect();
    Tensor::from_data(TensorData::new(v, [2, CONTEXT]), device)
}

/// The control network: policy body and heads, and the value function's own body and head.
#[derive(Module, Debug)]
pub struct ControlNet {
    body: ControlBody,
    heads: Linear,
    value_body: ControlBody,
    value_head: Linear,
}

impl ControlNet {
    /// The `architecture` name of its checkpoints (a network of fixed sizes).
    pub const ARCHITECTURE: &str = "pvn2-control";

    /// Fresh weights on `device`.
    pub fn new(device: &Device) -> Self {
        Self {
            body: ControlBody::new(device),
            heads: LinearConfig::new(32, 5).init(device),
            value_body: ControlBody::new(device),
            value_head: LinearConfig::new(32, 1).init(device),
        }
    }

    /// The action distribution of each input.
    pub fn forward(&self, x: &ControlInput) -> ActionDistribution {
        let out = self.heads.forward(self.body.forward(x));
        let b = out.dims()[0];
        let col = |i: usize| out.clone().narrow(1, i, 1).reshape([b]);
        ActionDistribution {
            v_mean: col(0),
            v_std: softplus(col(1), 1.0).add_scalar(1e-3),
            w_mean: col(2),
            w_std: softplus(col(3), 1.0).add_scalar(1e-3),
            stop_logit: col(4),
        }
    }

    /// The same network with both action standard deviations set to `std` (normalised units)
    /// for every input: the heads' speed and yaw-rate std columns get zero weights and the
    /// bias whose softplus (plus the 1e-3 floor) is `std`. Behaviour cloning fits only the
    /// means, so a cloned network's stds are whatever its trained features make of random
    /// weights (several units: most samples then fall outside the action range); PPO should
    /// start from a known exploration noise instead.
    pub fn with_action_std(mut self, std: f64) -> Self {
        let device = self.heads.weight.val().device();
        // softplus^-1(y) = ln(e^y - 1), exact enough in f64 for y in (0, ~30].
        let raw = ((std - 1e-3).max(1e-6).exp_m1()).ln() as f32;
        let keep =
            Tensor::<1>::from_data(TensorData::new(vec![1f32, 0., 1., 0., 1.], [5]), &device);
        let set = keep.clone().neg().add_scalar(1.0).mul_scalar(raw);
        let keep_rows = keep.clone().reshape([1, 5]);
        self.heads.weight = self.heads.weight.map(|w| w * keep_rows);
        self.heads.bias = self.heads.bias.map(|b| b.map(|b| b * keep + set));
        self
    }

    /// The value estimate of each input, `[b]`.
    pub fn value(&self, x: &ControlInput) -> Tensor<1> {
        let b = x.visitation.dims()[0];
        self.value_head
            .forward(self.value_body.forward(x))
            .reshape([b])
    }
}

/// The behaviour-cloning loss of PVN2-BC (REFERENCE.md A2): `-log P(stop label)` plus the
/// squared errors of the speed and yaw-rate means, against `targets` `[b, 3]` = (forward
/// speed / 0.7, yaw rate, stop 0/1), averaged over the batch.
pub fn bc_loss(d: &ActionDistribution, targets: Tensor<2>) -> Tensor<1> {
    let b = targets.dims()[0];
    let col = |i: usize| targets.clone().narrow(1, i, 1).reshape([b]);
    let (v, w, stop) = (col(0), col(1), col(2));
    let l = d.stop_logit.clone();
    let nll = (stop.clone() * log_sigmoid(l.clone())
        + stop.neg().add_scalar(1.0) * log_sigmoid(l.neg()))
    .neg();
    let mse = (d.v_mean.clone() - v).powi_scalar(2) + (d.w_mean.clone() - w).powi_scalar(2);
    (nll + mse).mean()
}

/// Behaviour-cloning targets from oracle actions (m/s, rad/s, stop).
pub fn bc_targets(actions: &[[f32; 3]], device: &Device) -> Tensor<2> {
    let data: Vec<f32> = actions
        .iter()
        .flat_map(|a| [a[0] / SPEED_SCALE as f32, a[1], a[2]])
        .collect();
    Tensor::from_data(TensorData::new(data, [actions.len(), 3]), device)
}

/// The commands flown at test time: the means, stopping when P(stop) exceeds `threshold`
/// (drif: 0.5, 0.1 for the behaviour-cloned variant).
pub fn greedy_commands(d: &ActionDistribution, threshold: f64) -> Vec<VelocityCommand> {
    greedy_decisions(d, threshold)
        .into_iter()
        .map(|(c, _)| c)
        .collect()
}

/// [`greedy_commands`] with each sample's P(stop), for watchers of a flight.
pub fn greedy_decisions(d: &ActionDistribution, threshold: f64) -> Vec<(VelocityCommand, f32)> {
    let v = to_vec(d.v_mean.clone()).unwrap_or_default();
    let w = to_vec(d.w_mean.clone()).unwrap_or_default();
    let p = to_vec(sigmoid(d.stop_logit.clone())).unwrap_or_default();
    v.iter()
        .zip(&w)
        .zip(&p)
        .map(|((v, w), p)| {
            let c = VelocityCommand {
                v_forward: (f64::from(*v) * SPEED_SCALE).clamp(0.0, SPEED_SCALE),
                yaw_rate: f64::from(*w).clamp(-1.0, 1.0),
                stop: f64::from(*p) > threshold,
            };
            (c, *p)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};

    /// Visitation crops with a goal blob left, right or at the centre, and the action that
    /// should follow: turn towards it, or stop on it.
    fn batch(n: usize, offset: usize, device: &Device) -> (ControlInput, Vec<[f32; 3]>) {
        let mut vis = vec![0.0f32; n * 2 * CROP * CROP];
        let mut actions = Vec::with_capacity(n);
        for i in 0..n {
            let kind = (i + offset) % 3;
            // Columns: +col is forward; rows: +row is left (see map.rs).
            let (row, col, action) = match kind {
                0 => (12, 10, [0.35, 0.6, 0.0]),
                1 => (3, 10, [0.35, -0.6, 0.0]),
                _ => (8, 8, [0.0, 0.0, 1.0]),
            };
            for ch in 0..2 {
                vis[((i * 2 + ch) * CROP + row) * CROP + col] = 1.0;
            }
            actions.push(action);
        }
        let input = ControlInput {
            visitation: Tensor::from_data(TensorData::new(vis, [n, 2, CROP, CROP]), device),
            structure: Tensor::zeros([n, 2, CROP, CROP], device),
            outside: Tensor::zeros([n, 2], device),
        };
        (input, actions)
    }

    #[test]
    fn behaviour_cloning_learns_to_turn_towards_the_goal_and_stop_on_it() {
        let device = Device::flex().autodiff();
        let mut net = crate::seeded_init::seeded(&device, 11, ControlNet::new);
        let mut optim: ModuleOptimizer = AdamConfig::new().init();
        let (x, actions) = batch(24, 0, &device);
        let y = bc_targets(&actions, &device);
        let first: f32 = bc_loss(&net.forward(&x), y.clone()).into_scalar();
        for _ in 0..150 {
            let loss = bc_loss(&net.forward(&x), y.clone());
            let grads = GradientsParams::from_grads(loss.backward(), &net);
            net = optim.step(3e-3, net, grads);
        }
        let last: f32 = bc_loss(&net.forward(&x), y).into_scalar();
        assert!(last < 0.2 * first, "loss {first:.3} -> {last:.3}");
        let (x, actions) = batch(6, 1, &device);
        let cmds = greedy_commands(&net.forward(&x), 0.5);
        for (c, a) in cmds.iter().zip(&actions) {
            assert_eq!(c.stop, a[2] == 1.0, "{c:?} for {a:?}");
            if a[2] == 0.0 {
                assert_eq!(c.yaw_rate > 0.0, a[1] > 0.0, "{c:?} for {a:?}");
                assert!(c.v_forward > 0.1 && c.v_forward <= SPEED_SCALE);
            }
        }
        assert_eq!(net.value(&x).dims(), [6]);
    }

    /// After behaviour cloning the stds are arbitrary; the reset makes both exactly the asked
    /// value for every input and leaves the means, the stop logit and the value alone.
    #[test]
    fn the_action_std_reset_sets_both_stds_and_keeps_the_rest() -> Result<(), crate::LearnError> {
        let device = Device::flex();
        let net = crate::seeded_init::seeded(&device, 12, ControlNet::new);
        let (x, _) = batch(6, 1, &device);
        let before = net.forward(&x);
        let value = to_vec(net.value(&x))?;
        let net = net.with_action_std(0.2);
        let after = net.forward(&x);
        for std in [after.v_std.clone(), after.w_std.clone()] {
            for s in to_vec(std)? {
                assert!((s - 0.2).abs() < 1e-5, "std {s}");
            }
        }
        for (a, b) in [
            (before.v_mean, after.v_mean),
            (before.w_mean, after.w_mean),
            (before.stop_logit, after.stop_logit),
        ] {
            assert_eq!(to_vec(a)?, to_vec(b)?);
        }
        assert_eq!(to_vec(net.value(&x))?, value);
        Ok(())
    }

    #[test]
    fn inputs_from_stage1_crop_the_centre_and_carry_the_outside_mass() {
        let device = Device::flex();
        let cells = 32;
        let k = cells * cells + 1;
        // All the mass on the outside outcome.
        let mut l = vec![-30.0f32; k];
        l[k - 1] = 30.0;
        let logits = VisitationLogits {
            trajectory: Tensor::from_data(TensorData::new(l.clone(), [1, k]), &device),
            goal: Tensor::from_data(TensorData::new(l, [1, k]), &device),
        };
        let x = ControlInput::from_stage1(
            &logits,
            Tensor::ones([1, cells, cells], &device),
            Tensor::ones([1, cells, cells], &device),
            cells,
        );
        assert_eq!(x.visitation.dims(), [1, 2, CROP, CROP]);
        assert_eq!(x.structure.dims(), [1, 2, CROP, CROP]);
        let out = to_vec(x.outside).unwrap_or_default();
        assert!(out.iter().all(|p| (p - 1.0).abs() < 1e-5), "{out:?}");
    }
}
