//! The placeholder context of few-shot PVN2 (REFERENCE.md A, A2): the instruction, with each
//! object reference replaced by the placeholder ([`super::reference_spotting`]), is read by
//! a bidirectional LSTM, and its output at each placeholder is that reference's context
//! vector. The vector holds what the instruction says to do with the object (pass it, stop
//! before it, go around it), never which object it is. The context-grounding map
//! ([`context_grounding_map`]) is the mean over references of the reference's grounding
//! mask times its context vector. The few-shot Stage 1 reads that map where plain PVN2
//! reads object features.

use burn::module::Module;
use burn::nn::{BiLstm, BiLstmConfig, Embedding, EmbeddingConfig};
use burn::tensor::{Device, Int, Tensor, TensorData};

use super::reference_spotting::PLACEHOLDER;
use crate::text::{Vocabulary, tokenize};

/// Hidden size per direction (drif: 20).
pub const HIDDEN: usize = 20;
/// Context vector length: both directions.
pub const CONTEXT: usize = 2 * HIDDEN;
/// Word embedding size.
pub const EMBEDDING: usize = 32;

/// The placeholder's token as [`tokenize`] spells it.
pub fn placeholder_token() -> String {
    tokenize(PLACEHOLDER).into_iter().next().unwrap_or_default()
}

/// Word ids of a placeholder text and the token positions of its placeholders.
pub fn encode(vocab: &Vocabulary, text: &str) -> (Vec<usize>, Vec<usize>) {
    let token = placeholder_token();
    let positions = tokenize(text)
        .iter()
        .enumerate()
        .filter(|(_, w)| **w == token)
        .map(|(i, _)| i)
        .collect();
    (vocab.encode(text), positions)
}

/// Word embeddings and the bidirectional LSTM.
#[derive(Module, Debug)]
pub struct PlaceholderContext {
    embedding: Embedding,
    lstm: BiLstm,
}

impl PlaceholderContext {
    /// Fresh weights for a vocabulary of `vocabulary` ids (seed them with
    /// [`crate::seeded_init::seeded`]).
    pub fn new(vocabulary: usize, device: &Device) -> Self {
        Self {
            embedding: EmbeddingConfig::new(vocabulary.max(1), EMBEDDING).init(device),
            lstm: BiLstmConfig::new(EMBEDDING, HIDDEN, true).init(device),
        }
    }

    /// The context vectors `[positions.len(), CONTEXT]` of one sentence's word `ids` at the
    /// placeholder `positions` (each < `ids.len()`); `None` without a placeholder.
    pub fn forward(
        &self,
        ids: &[usize],
        positions: &[usize],
        device: &Device,
    ) -> Option<Tensor<2>> {
        if positions.is_empty() || ids.is_empty() || positions.iter().any(|&p| p >= ids.len()) {
            return None;
        }
        let t = ids.len();
        let data: Vec<i64> = ids.iter().map(|&i| i as i64).collect();
        let x = Tensor::<2, Int>::from_data(TensorData::new(data, [1, t]), device);
        let (out, _) = self.lstm.forward(self.embedding.forward(x), None);
        let out = out.reshape([t, CONTEXT]);
        let at: Vec<i64> = positions.iter().map(|&p| p as i64).collect();
        let at = Tensor::<1, Int>::from_data(TensorData::new(at, [positions.len()]), device);
        Some(out.select(0, at))
    }
}

/// The context-grounding map `[CONTEXT, cells]`: the mean over references of each
/// reference's mask `masks[k]` (one value per map cell, `[k, cells]`) times its context
/// vector `contexts[k]` (`[k, CONTEXT]`). Differentiable in the contexts.
pub fn context_grounding_map(masks: Tensor<2>, contexts: Tensor<2>) -> Tensor<2> {
    let k = masks.dims()[0].max(1) as f32;
    contexts.transpose().matmul(masks).div_scalar(k)
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::{Linear, LinearConfig};
    use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
    use burn::tensor::activation::sigmoid;

    use crate::tensors::to_vec;

    #[test]
    fn the_map_is_the_mean_of_masks_times_contexts() {
        let device = Device::flex();
        // Two references over three cells; contexts of length 2 (for the hand computation).
        let masks = Tensor::<2>::from_data(
            TensorData::new(vec![1.0, 0.5, 0.0, 0.0, 1.0, 1.0], [2, 3]),
            &device,
        );
        let ctx =
            Tensor::<2>::from_data(TensorData::new(vec![2.0, 0.0, 0.0, 4.0], [2, 2]), &device);
        let m = to_vec(context_grounding_map(masks, ctx)).expect("values");
        // Channel 0 = (2 * [1, .5, 0] + 0) / 2; channel 1 = (0 + 4 * [0, 1, 1]) / 2.
        assert_eq!(m, vec![1.0, 0.5, 0.0, 0.0, 2.0, 2.0]);
    }

    #[derive(Module, Debug)]
    struct RoleModel {
        context: PlaceholderContext,
        head: Linear,
    }

    /// The context alone tells the goal reference from one to pass: trained with a linear
    /// head on templates, the roles of held-out word orders come out right.
    #[test]
    fn contexts_learn_what_the_instruction_does_with_each_object() {
        let p = PLACEHOLDER;
        // (text, whether each placeholder is where the drone stops)
        let train: Vec<(String, Vec<bool>)> = vec![
            (
                format!("go straight and stop before reaching {p}"),
                vec![true],
            ),
            (format!("fly past {p} and stop at {p}"), vec![false, true]),
            (
                format!("go around {p} on the left then stop near {p}"),
                vec![false, true],
            ),
            (format!("stop at {p}"), vec![true]),
            (
                format!("pass {p} and then {p} and stop before {p}"),
                vec![false, false, true],
            ),
            (format!("turn right at {p} and stop"), vec![true]),
            (
                format!("fly between {p} and {p} then stop at {p}"),
                vec![false, false, true],
            ),
        ];
        let held: Vec<(String, Vec<bool>)> = vec![
            (
                format!("fly past {p} and then stop near {p}"),
                vec![false, true],
            ),
            (
                format!("go around {p} and stop before reaching {p}"),
                vec![false, true],
            ),
        ];
        let all: Vec<&str> = train.iter().chain(&held).map(|(t, _)| t.as_str()).collect();
        let vocab = Vocabulary::build(all.iter().copied(), 1);
        let device = Device::flex().autodiff();
        let mut model = crate::seeded_init::seeded(&device, 5, |d| RoleModel {
            context: PlaceholderContext::new(vocab.len(), d),
            head: LinearConfig::new(CONTEXT, 1).init(d),
        });
        let mut optim: ModuleOptimizer = AdamConfig::new().init();
        for step in 0..300 {
            let (text, roles) = &train[step % train.len()];
            let (ids, pos) = encode(&vocab, text);
            assert_eq!(pos.len(), roles.len(), "{text}");
            let ctx = model
                .context
                .forward(&ids, &pos, &device)
                .expect("placeholders");
            let logits = model.head.forward(ctx).reshape([roles.len()]);
            let y: Vec<f32> = roles.iter().map(|&r| f32::from(u8::from(r))).collect();
            let y = Tensor::<1>::from_data(TensorData::new(y, [roles.len()]), &device);
            let p = sigmoid(logits).clamp(1e-6, 1.0 - 1e-6);
            let loss = (y.clone() * p.clone().log() + (y.neg() + 1.0) * (p.neg() + 1.0).log())
                .mean()
                .neg();
            let grads = GradientsParams::from_grads(loss.backward(), &model);
            model = optim.step(3e-3, model, grads);
        }
        let model = model.valid();
        let plain = Device::flex();
        for (text, roles) in train.iter().chain(&held) {
            let (ids, pos) = encode(&vocab, text);
            let ctx = model
                .context
                .forward(&ids, &pos, &plain)
                .expect("placeholders");
            let out = to_vec(sigmoid(model.head.forward(ctx))).expect("values");
            let got: Vec<bool> = out.iter().map(|&v| v > 0.5).collect();
            assert_eq!(&got, roles, "{text}: {out:?}");
        }
    }
}
