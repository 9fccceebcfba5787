//! SuReAL's two learners running at once on the actor/learner runtime ([`crate::runtime`]).
//!
//! The supervised learner (the calling thread) trains Stage 1 on the oracle data plus every
//! state the RL side visits, appended as it arrives; after every `supervised_steps_per_epoch`
//! steps it publishes Stage 1's weights. The RL learner (its own thread, with its own
//! renderer) takes the newest published Stage 1 before each iteration, flies its rollouts,
//! updates Stage 2 by PPO and sends the visited states back. Weights and states cross the
//! runtime's channels as bytes (safetensors, oracle-data shards), so either side could live
//! elsewhere. Each side can get its own rayon pool, which is how the cores are shared.

use std::sync::Arc;
use std::time::{Duration, Instant};

use aviary_sim::episode::vision::VisionConfig;
use aviary_sim::render::Renderer;
use burn::tensor::Device;
use rand::RngExt;
use serde::{Deserialize, Serialize};

use crate::LearnError;
use crate::pipeline::Progress;
use crate::pvn::control::ControlNet;
use crate::pvn::oracle_data::{OracleEpisode, encode_shard};
use crate::pvn::policy::Pvn2Networks;
use crate::pvn::stage1::{Stage1Example, Stage1Trainer};
use crate::runtime::cancel::Cancel;
use crate::runtime::samples::{LocalSamples, SampleBatch, SampleChannel};
use crate::runtime::weights::{LocalWeights, WeightChannel, Weights};
use crate::tensors::{weights_from_bytes, weights_to_bytes};
use crate::text::Vocabulary;

use super::rl_learner::{RlIterationReport, RlLearner};
use super::state::{RlCheckpoints, SupervisedProgress, SurealState, unpack};
pub use crate::pvn::sureal_config::SurealConfig;

/// Name of Stage 1's part in a publication.
pub const STAGE1: &str = "stage1";

/// What a SuReAL run did.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SurealReport {
    /// Every RL iteration's report, in order.
    pub rl: Vec<RlIterationReport>,
    /// The Stage 1 version each RL iteration flew (never decreasing).
    pub stage1_versions: Vec<u64>,
    /// Stage 1 publications.
    pub published: u64,
    /// Supervised steps taken.
    pub supervised_steps: u64,
    /// Mean supervised loss of each supervised epoch, nats per step.
    pub supervised_loss: Vec<f64>,
    /// Oracle episodes the supervised learner started with.
    pub oracle_episodes: usize,
    /// Visited episodes the RL side added.
    pub visited_episodes: usize,
    /// How the cores were shared, e.g. "rl 1 thread, supervised 1 thread".
    pub cores: String,
    /// Wall time, seconds.
    pub seconds: f64,
}

/// The run's end state: both learners and the report.
pub struct SurealOutcome {
    /// The supervised learner (Stage 1).
    pub stage1: Stage1Trainer,
    /// The RL learner (Stage 2).
    pub rl: RlLearner,
    /// The grown dataset: the oracle episodes and then every visited one.
    pub dataset: Vec<OracleEpisode>,
    /// What happened.
    pub report: SurealReport,
}

fn pool(threads: usize) -> Result<Option<rayon::ThreadPool>, LearnError> {
    if threads == 0 {
        return Ok(None);
    }
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map(Some)
        .map_err(|e| LearnError::Invalid(aviary_proto::FieldError::new("threads", e.to_string())))
}

fn in_pool<R: Send>(pool: &Option<rayon::ThreadPool>, f: impl FnOnce() -> R + Send) -> R {
    match pool {
        Some(p) => p.install(f),
        None => f(),
    }
}

fn describe(threads: usize) -> String {
    match threads {
        0 => "the shared pool".into(),
        1 => "1 thread".into(),
        n => format!("{n} threads"),
    }
}

/// The supervised learner's progress as its checkpoint records it.
fn supervised_progress(report: &SurealReport, version: u64) -> SupervisedProgress {
    SupervisedProgress {
        version,
        published: report.published,
        steps: report.supervised_steps,
        losses: report.supervised_loss.clone(),
    }
}

/// Header of a visited-state batch: the RL iteration's report.
fn header(r: &RlIterationReport) -> Result<Vec<u8>, LearnError> {
    serde_json::to_vec(r).map_err(|e| LearnError::Data {
        path: "sureal batch header".into(),
        problem: e.to_string(),
    })
}

/// How long the RL side runs, when it evaluates its greedy policy and when it checkpoints.
#[derive(Debug, Clone, Copy)]
struct RlSchedule {
    /// Iterations of the whole run (a resumed learner has done some already).
    iterations: usize,
    /// Evaluate every this many iterations (0: never)...
    eval_every: usize,
    /// ...on this many held-out instructions.
    eval_episodes: usize,
    /// Checkpoint every this many iterations (with a state directory).
    checkpoint_every: usize,
}

impl RlSchedule {
    /// A run's schedule.
    fn of(cfg: &SurealConfig) -> Self {
        Self {
            iterations: cfg.rl_iterations,
            eval_every: cfg.eval_every,
            eval_episodes: cfg.eval_episodes,
            checkpoint_every: cfg.checkpoint_every,
        }
    }
}

/// The greedy policy's success rate and mean EMD on the first `episodes` held-out
/// instructions of `world`.
fn greedy_eval(
    renderer: &mut Renderer,
    nets: &Pvn2Networks,
    world: aviary_proto::WorldKind,
    episodes: usize,
    vision: &VisionConfig,
    device: &Device,
) -> Result<(f64, f64), LearnError> {
    let set = crate::pvn::eval::EvalSet::Generated {
        world,
        landmarks: aviary_proto::world::LandmarkSet::Catalogue,
        start_heading: aviary_proto::world::StartHeading::default(),
        first_seed: crate::pvn::eval::EVAL_SEED_BASE,
        episodes,
    };
    let mut make =
        |n: usize| -> Result<Box<dyn aviary_sim::episode::vision::BatchImagePolicy>, LearnError> {
            Ok(Box::new(crate::pvn::policy::Pvn2Policy::new(
                nets.clone(),
                vision.clone(),
                0.5,
                device.clone(),
                n,
                false,
            )))
        };
    let r = crate::pvn::eval::evaluate(
        renderer,
        &set,
        vision,
        episodes,
        "sureal",
        &mut make,
        &mut |_| {},
    )?;
    Ok((r.all.success_rate, r.all.emd_m))
}

/// The RL side: from the newest Stage 1 publication, PPO iterations until the learner has
/// done `schedule.iterations`, each sending its visited states; checkpointed into
/// `checkpoints` on schedule and when it stops.
#[allow(clippy::too_many_arguments)]
fn rl_side(
    mut learner: RlLearner,
    mut nets: Pvn2Networks,
    schedule: RlSchedule,
    checkpoints: Option<&RlCheckpoints>,
    vision: &VisionConfig,
    weights: &dyn WeightChannel,
    samples: &dyn SampleChannel,
    cancel: &Cancel,
    device: &Device,
) -> Result<(RlLearner, Vec<u64>), LearnError> {
    let mut renderer = Renderer::new().map_err(|e| LearnError::Sim(e.to_string()))?;
    let mut version: Option<u64> = None;
    let mut used = Vec::new();
    while learner.iterations() < schedule.iterations as u64 {
        if cancel.is_cancelled() {
            break;
        }
        // The first iteration waits for the first publication; later ones take whatever is
        // newer without waiting.
        let wait = if version.is_none() {
            Duration::from_secs(600)
        } else {
            Duration::ZERO
        };
        match weights.wait_newer(version, wait, cancel) {
            Ok(Some(w)) => {
                let bytes = w.part(STAGE1).ok_or_else(|| LearnError::Checkpoint {
                    path: format!("stage 1 publication v{}", w.version),
                    problem: "no stage1 part".into(),
                })?;
                nets.stage1 = weights_from_bytes(nets.cfg.init(nets.vocab.len(), device), bytes)?;
                version = Some(w.version);
            }
            Ok(None) => {}
            Err(crate::runtime::RuntimeError::Cancelled) => break,
            Err(e) => return Err(e.into()),
        }
        let Some(v) = version else {
            return Err(LearnError::Sim("no Stage 1 weights were published".into()));
        };
        let (mut report, rollouts) = learner.iteration(&mut renderer, &nets, vision, true)?;
        if schedule.eval_every > 0
            && schedule.eval_episodes > 0
            && (report.iteration + 1).is_multiple_of(schedule.eval_every as u64)
        {
            let greedy = Pvn2Networks {
                control: learner.control(),
                ..nets.clone()
            };
            let world = learner.world();
            let (success, emd) = greedy_eval(
                &mut renderer,
                &greedy,
                world,
                schedule.eval_episodes,
                vision,
                device,
            )?;
            report.eval_success = Some(success);
            report.eval_emd_m = Some(emd);
        }
        let visited: Vec<OracleEpisode> = rollouts.into_iter().filter_map(|e| e.visited).collect();
        let batch = SampleBatch {
            worker: "sureal-rl".into(),
            round: report.iteration,
            weights_version: v,
            header: header(&report)?,
            payload: encode_shard(
                &visited,
                vision.intrinsics.width as usize,
                vision.intrinsics.height as usize,
            )
            .map_err(LearnError::Sim)?,
        };
        used.push(v);
        match samples.send(batch, cancel) {
            Ok(()) => {}
            Err(crate::runtime::RuntimeError::Cancelled) => break,
            Err(e) => return Err(e.into()),
        }
        if let Some(c) = checkpoints
            && learner
                .iterations()
                .is_multiple_of(schedule.checkpoint_every.max(1) as u64)
        {
            c.save(&learner)?;
        }
    }
    if let Some(c) = checkpoints {
        c.save(&learner)?;
    }
    Ok((learner, used))
}

/// Takes one visited-state batch in: journalled first (with a state directory, so a resumed
/// run has exactly the data this one had), then added to the dataset and the report, its
/// metrics sent.
fn take_batch(
    batch: SampleBatch,
    report: &mut SurealReport,
    dataset: &mut Vec<OracleEpisode>,
    state: &mut Option<SurealState>,
    progress: &mut dyn Progress,
) -> Result<(), LearnError> {
    let (r, visited) = unpack(&batch)?;
    if let Some(s) = state.as_mut() {
        s.record(&batch)?;
    }
    report.visited_episodes += visited.len();
    report.stage1_versions.push(batch.weights_version);
    dataset.extend(visited);
    progress.update(
        r.iteration + 1,
        &format!(
            "RL return {:.3}, Stage 1 v{}",
            r.mean_return, batch.weights_version
        ),
    );
    rl_metrics(&r, progress);
    report.rl.push(r);
    Ok(())
}

/// One RL iteration's metrics (the job page's charts).
fn rl_metrics(r: &RlIterationReport, progress: &mut dyn Progress) {
    let i = r.iteration;
    progress.metric("rl/mean_return", i, r.mean_return);
    progress.metric("rl/success", i, r.success);
    progress.metric("rl/policy_loss", i, r.ppo.policy_loss);
    progress.metric("rl/value_loss", i, r.ppo.value_loss);
    progress.metric("rl/entropy", i, r.ppo.entropy);
    progress.metric("rl/approx_kl", i, r.ppo.approx_kl);
    if let (Some(s), Some(e)) = (r.eval_success, r.eval_emd_m) {
        progress.metric("rl/eval_success", i, s);
        progress.metric("rl/eval_emd_m", i, e);
    }
    for (name, v) in [
        "visitation",
        "exploration",
        "stop",
        "step",
        "action",
        "off_path",
    ]
    .iter()
    .zip(r.components)
    {
        progress.metric(&format!("rl/reward/{name}"), i, v);
    }
}

/// Where both learners start: from what `state_dir` holds (the batches taken in are added
/// back to `dataset` and `report`, without their metrics again: a job's event stream has
/// them already), else from the given `stage1` and `control`. Returns the state, the
/// supervised learner, its newest published version and the RL learner.
#[allow(clippy::too_many_arguments)]
fn starting_learners(
    cfg: &SurealConfig,
    stage1: Stage1Trainer,
    control: ControlNet,
    vocab: &Vocabulary,
    state_dir: Option<&std::path::Path>,
    report: &mut SurealReport,
    dataset: &mut Vec<OracleEpisode>,
    device: &Device,
    progress: &mut dyn Progress,
) -> Result<(Option<SurealState>, Stage1Trainer, u64, RlLearner), LearnError> {
    let Some(dir) = state_dir else {
        report.published = 1;
        let learner = fresh_rl_learner(cfg, control, device)?;
        return Ok((None, stage1, 0, learner));
    };
    let (state, resumed) =
        SurealState::open(dir, &cfg.rl, &stage1.cfg, vocab.len(), cfg.seed, device)?;
    let (stage1, version) = match resumed.supervised {
        Some((trainer, p)) => {
            progress.log(&format!(
                "SuReAL: resuming the supervised learner at step {} (Stage 1 v{})",
                trainer.step, p.version
            ));
            report.published = p.published;
            report.supervised_steps = p.steps;
            report.supervised_loss = p.losses;
            (trainer, p.version)
        }
        None => {
            report.published = 1;
            (stage1, 0)
        }
    };
    for b in &resumed.batches {
        let (r, visited) = unpack(b)?;
        report.visited_episodes += visited.len();
        report.stage1_versions.push(b.weights_version);
        dataset.extend(visited);
        report.rl.push(r);
    }
    let learner = match resumed.rl {
        Some(l) => {
            progress.log(&format!(
                "SuReAL: resuming the RL learner after {} iterations ({} visited episodes kept)",
                l.iterations(),
                report.visited_episodes
            ));
            l
        }
        None => fresh_rl_learner(cfg, control, device)?,
    };
    Ok((Some(state), stage1, version, learner))
}

/// A new RL learner on `control`, its action spread reset first (`rl.initial_action_std`):
/// behaviour cloning fits only the means.
fn fresh_rl_learner(
    cfg: &SurealConfig,
    control: ControlNet,
    device: &Device,
) -> Result<RlLearner, LearnError> {
    let control = if cfg.rl.initial_action_std > 0.0 {
        control.with_action_std(cfg.rl.initial_action_std)
    } else {
        control
    };
    RlLearner::new(cfg.rl.clone(), control, device, cfg.seed)
}

/// SuReAL's supervised side needs oracle flights to start from.
fn require_oracle(dataset: &[OracleEpisode]) -> Result<(), LearnError> {
    if dataset.is_empty() {
        return Err(LearnError::Data {
            path: "sureal".into(),
            problem: "no oracle episodes to train Stage 1 on".into(),
        });
    }
    Ok(())
}

/// Where each side of a run computes, as its report says.
fn cores(cfg: &SurealConfig) -> String {
    format!(
        "rl {}, supervised {}",
        describe(cfg.rl_threads),
        describe(cfg.supervised_threads)
    )
}

/// Publishes Stage 1's weights as `version` for the RL side.
fn publish_stage1(
    weights: &LocalWeights,
    t: &Stage1Trainer,
    version: u64,
) -> Result<(), LearnError> {
    let bytes = Arc::new(weights_to_bytes(&t.inference())?);
    weights.publish(Weights {
        version,
        step: t.step,
        parts: vec![(STAGE1.into(), bytes)],
    })?;
    Ok(())
}

/// Takes in every batch the RL side has sent so far (all of them, even after one fails:
/// the last error is returned).
fn take_waiting_batches(
    samples: &dyn SampleChannel,
    report: &mut SurealReport,
    dataset: &mut Vec<OracleEpisode>,
    state: &mut Option<SurealState>,
    progress: &mut dyn Progress,
) -> Result<(), LearnError> {
    let mut result = Ok(());
    match samples.drain() {
        Ok(batches) => {
            for b in batches {
                if let Err(e) = take_batch(b, report, dataset, state, progress) {
                    result = Err(e);
                }
            }
        }
        Err(e) => result = Err(e.into()),
    }
    result
}

/// The end of a supervised epoch: Stage 1 published as `version`, then (with a state
/// directory) saved with the supervised side's progress.
fn end_epoch(
    publish: &dyn Fn(&Stage1Trainer, u64) -> Result<(), LearnError>,
    stage1: &Stage1Trainer,
    vocab: &Vocabulary,
    version: u64,
    report: &mut SurealReport,
    state: &Option<SurealState>,
) -> Result<(), LearnError> {
    publish(stage1, version)?;
    report.published += 1;
    if let Some(s) = state {
        s.save_supervised(stage1, vocab, &supervised_progress(report, version))?;
    }
    Ok(())
}

/// Runs SuReAL from `stage1` (a supervised start, or fresh) and `control` until
/// `cfg.rl_iterations` RL iterations are done or `progress` cancels. With `state_dir` both
/// learners and the grown dataset are kept there as they go ([`super::state`]) and a run
/// that finds state there continues from it (the given `stage1` and `control` are then only
/// used for what was not saved yet).
#[allow(clippy::too_many_arguments)]
pub fn run_sureal(
    cfg: &SurealConfig,
    stage1: Stage1Trainer,
    vocab: &Vocabulary,
    control: ControlNet,
    oracle: Vec<OracleEpisode>,
    vision: &VisionConfig,
    state_dir: Option<&std::path::Path>,
    device: &Device,
    progress: &mut dyn Progress,
) -> Result<SurealOutcome, LearnError> {
    let t0 = Instant::now();
    let rl_pool = pool(cfg.rl_threads)?;
    let sup_pool = pool(cfg.supervised_threads)?;
    let weights = Arc::new(LocalWeights::new());
    let samples = Arc::new(LocalSamples::new(cfg.queue.max(1)));
    let cancel = Cancel::new();
    let mut report = SurealReport {
        oracle_episodes: oracle.len(),
        cores: cores(cfg),
        ..SurealReport::default()
    };
    let mut dataset = oracle;
    require_oracle(&dataset)?;
    let publish = |t: &Stage1Trainer, version: u64| publish_stage1(weights.as_ref(), t, version);
    let (mut state, mut stage1, mut version, learner) = starting_learners(
        cfg,
        stage1,
        control,
        vocab,
        state_dir,
        &mut report,
        &mut dataset,
        device,
        progress,
    )?;
    publish(&stage1, version)?;
    let rl_checkpoints = state.as_ref().map(SurealState::rl_checkpoints);
    let mut used_before: Vec<u64> = report.stage1_versions.clone();
    let nets = Pvn2Networks {
        cfg: stage1.cfg.clone(),
        stage1: stage1.inference(),
        control: learner.control(),
        vocab: vocab.clone(),
        grounder: None,
    };
    progress.stage("sureal", cfg.rl_iterations as u64);
    progress.update(learner.iterations(), "resumed");
    let ad = device.clone().autodiff();
    let mut rng = aviary_sim::rng::stream(cfg.seed ^ stage1.step, 0x5e);
    let outcome = std::thread::scope(|scope| -> Result<_, LearnError> {
        let (w, s, c) = (weights.clone(), samples.clone(), cancel.clone());
        let rl_pool = &rl_pool;
        let schedule = RlSchedule::of(cfg);
        let rl_checkpoints = rl_checkpoints.as_ref();
        let rl = scope.spawn(move || {
            let r = in_pool(rl_pool, || {
                rl_side(
                    learner,
                    nets,
                    schedule,
                    rl_checkpoints,
                    vision,
                    w.as_ref(),
                    s.as_ref(),
                    &c,
                    device,
                )
            });
            // However the RL side ended, the supervised side stops with it.
            c.cancel();
            r
        });
        let mut epoch_loss = (0.0, 0usize);
        let mut result: Result<(), LearnError> = Ok(());
        while !cancel.is_cancelled() {
            if progress.cancelled() {
                cancel.cancel();
                break;
            }
            result = take_waiting_batches(
                samples.as_ref(),
                &mut report,
                &mut dataset,
                &mut state,
                progress,
            );
            if result.is_err() {
                cancel.cancel();
                break;
            }
            let i = rng.random_range(0..dataset.len());
            let ex = Stage1Example::new(&stage1.cfg, &dataset[i], vocab, vision, &ad);
            let loss = in_pool(&sup_pool, || {
                stage1.train_step(&ex, cfg.supervised_learning_rate)
            });
            match loss {
                Ok(l) => {
                    epoch_loss.0 += f64::from(l);
                    epoch_loss.1 += 1;
                }
                Err(e) => {
                    result = Err(e);
                    cancel.cancel();
                    break;
                }
            }
            report.supervised_steps += 1;
            if epoch_loss.1 >= cfg.supervised_steps_per_epoch.max(1) {
                let mean = epoch_loss.0 / epoch_loss.1 as f64;
                progress.metric("supervised/loss", stage1.step, mean);
                report.supervised_loss.push(mean);
                epoch_loss = (0.0, 0);
                version += 1;
                if let Err(e) = end_epoch(&publish, &stage1, vocab, version, &mut report, &state) {
                    result = Err(e);
                    cancel.cancel();
                    break;
                }
            }
        }
        let rl = rl
            .join()
            .map_err(|_| LearnError::Sim("the RL learner panicked".into()))?;
        // Batches the RL side sent after the supervised side's last look.
        for b in samples.drain()? {
            take_batch(b, &mut report, &mut dataset, &mut state, progress)?;
        }
        result?;
        if let Some(s) = &state {
            s.save_supervised(&stage1, vocab, &supervised_progress(&report, version))?;
        }
        rl
    })?;
    let (rl, used) = outcome;
    used_before.extend(used);
    debug_assert_eq!(used_before, report.stage1_versions);
    if progress.cancelled() {
        return Err(LearnError::Cancelled);
    }
    report.seconds = t0.elapsed().as_secs_f64();
    Ok(SurealOutcome {
        stage1,
        rl,
        dataset,
        report,
    })
}

#[cfg(test)]
mod tests {
    use aviary_proto::WorldKind;

    use super::*;
    use crate::pipeline::Silent;
    use crate::pvn::oracle_data::decode_shard;
    use crate::pvn::oracle_data::{oracle_specs, record_oracle};
    use crate::pvn::stage1::Stage1Config;
    use crate::pvn::sureal_config::RlLearnerConfig;
    use crate::seeded_init::seeded;

    /// Two oracle flights of the generated `arena-cage` instructions from `first_seed` and
    /// their vocabulary.
    fn two_oracle_flights(
        first_seed: u64,
        vision: &VisionConfig,
    ) -> Result<(Vec<OracleEpisode>, Vocabulary), LearnError> {
        let mut renderer = Renderer::new().map_err(|e| LearnError::Sim(e.to_string()))?;
        let oracle = record_oracle(
            &mut renderer,
            &oracle_specs(WorldKind::ArenaCage, first_seed, 2),
            vision,
        )?;
        let vocab = Vocabulary::build(oracle.iter().map(|e| e.instruction.as_str()), 1);
        Ok((oracle, vocab))
    }

    /// Fresh networks, the same each call: Stage 1 seeded 3, Stage 2 seeded 4.
    fn untrained(vocab: &Vocabulary, device: &Device) -> (Stage1Trainer, ControlNet) {
        (
            Stage1Trainer::new(&Stage1Config::default(), vocab.len(), 3, device),
            seeded(device, 4, ControlNet::new),
        )
    }

    /// Both learners at once on one core each: every RL iteration's visited states reach the
    /// supervised learner's dataset, the RL side flies Stage 1 versions in publication order,
    /// and the run ends when the RL iterations are done.
    #[test]
    fn both_learners_run_and_exchange_weights_and_states() -> Result<(), LearnError> {
        let (device, vision) = (Device::flex(), VisionConfig::default());
        let (oracle, vocab) = two_oracle_flights(90, &vision)?;
        let (stage1, control) = untrained(&vocab, &device);
        let cfg = SurealConfig {
            rl: RlLearnerConfig {
                rollouts: 2,
                ..RlLearnerConfig::default()
            },
            rl_iterations: 3,
            supervised_steps_per_epoch: 1,
            ..SurealConfig::default()
        };
        let out = run_sureal(
            &cfg,
            stage1,
            &vocab,
            control,
            oracle,
            &vision,
            None,
            &device,
            &mut Silent,
        )?;
        let r = &out.report;
        assert_eq!(r.rl.len(), 3);
        assert_eq!(out.rl.iterations(), 3);
        assert_eq!(r.visited_episodes, 6);
        assert_eq!(out.dataset.len(), 2 + 6);
        assert_eq!(r.oracle_episodes, 2);
        assert!(
            r.stage1_versions.windows(2).all(|p| p[0] <= p[1]),
            "{:?}",
            r.stage1_versions
        );
        assert!(r.stage1_versions.iter().all(|&v| v < r.published));
        assert!(r.supervised_steps >= 1 && out.stage1.step == r.supervised_steps);
        assert_eq!(r.published, 1 + r.supervised_loss.len() as u64);
        assert_eq!(r.cores, "rl 1 thread, supervised 1 thread");
        Ok(())
    }

    /// Cancels once the supervised learner has taken in `after` RL iterations.
    struct CancelAfter {
        after: u64,
        seen: u64,
    }

    impl Progress for CancelAfter {
        fn stage(&mut self, _: &str, _: u64) {}
        fn update(&mut self, done: u64, _: &str) {
            self.seen = self.seen.max(done);
        }
        fn log(&mut self, _: &str) {}
        fn cancelled(&self) -> bool {
            self.seen >= self.after
        }
    }

    /// A run stopped after two RL iterations continues from its state directory: the RL
    /// learner's iterations go on from where its checkpoint was (none flown twice, none
    /// missing), the visited states of the first run are still in the dataset, and the
    /// supervised learner continues from its own checkpoint's step.
    #[test]
    fn a_stopped_run_resumes_both_learners_and_the_dataset() -> Result<(), LearnError> {
        let (device, vision) = (Device::flex(), VisionConfig::default());
        let (oracle, vocab) = two_oracle_flights(95, &vision)?;
        let cfg = SurealConfig {
            rl: RlLearnerConfig {
                rollouts: 2,
                ..RlLearnerConfig::default()
            },
            rl_iterations: 4,
            supervised_steps_per_epoch: 1,
            checkpoint_every: 1,
            eval_every: 0,
            ..SurealConfig::default()
        };
        let dir = std::env::temp_dir().join(format!("aviary-sureal-state-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let (stage1, control) = untrained(&vocab, &device);
        let first = run_sureal(
            &cfg,
            stage1,
            &vocab,
            control,
            oracle.clone(),
            &vision,
            Some(&dir),
            &device,
            &mut CancelAfter { after: 2, seen: 0 },
        );
        assert!(
            matches!(first, Err(LearnError::Cancelled)),
            "{:?}",
            first.err()
        );
        let stopped_at = crate::checkpoint::latest(&dir.join("stage1"))
            .and_then(|d| crate::checkpoint::load_config(&d).ok())
            .map(|c| c.step)
            .ok_or(LearnError::Sim("no supervised checkpoint".into()))?;
        let (stage1, control) = untrained(&vocab, &device);
        let out = run_sureal(
            &cfg,
            stage1,
            &vocab,
            control,
            oracle,
            &vision,
            Some(&dir),
            &device,
            &mut Silent,
        )?;
        let iterations: Vec<u64> = out.report.rl.iter().map(|r| r.iteration).collect();
        assert_eq!(iterations, vec![0, 1, 2, 3]);
        assert_eq!(out.rl.iterations(), 4);
        assert_eq!(out.report.visited_episodes, 8);
        assert_eq!(out.dataset.len(), 2 + 8);
        assert!(
            out.stage1.step > stopped_at,
            "{} <= {stopped_at}",
            out.stage1.step
        );
        assert_eq!(out.report.supervised_steps, out.stage1.step);
        let (journal, batches) =
            crate::runtime::journal::SampleJournal::open(&dir.join("visited.journal"))?;
        assert_eq!(journal.len(), 4);
        assert!(batches.iter().enumerate().all(|(i, b)| b.round == i as u64));
        let _ = std::fs::remove_dir_all(&dir);
        Ok(())
    }

    /// The RL side flies the newest publication, skipping older ones it never saw, and sends
    /// one batch of visited states per iteration.
    #[test]
    fn the_rl_side_flies_the_newest_stage1() -> Result<(), LearnError> {
        let device = Device::flex();
        let vision = VisionConfig::default();
        let vocab = Vocabulary::build(["go to the tree and stop"], 1);
        let s1 = Stage1Config::default();
        let trainer = Stage1Trainer::new(&s1, vocab.len(), 3, &device);
        let nets = Pvn2Networks {
            cfg: s1,
            stage1: trainer.inference(),
            control: seeded(&device, 4, ControlNet::new),
            vocab,
            grounder: None,
        };
        let weights = LocalWeights::new();
        let bytes = Arc::new(weights_to_bytes(&trainer.inference())?);
        for version in [0, 1] {
            weights.publish(Weights {
                version,
                step: version,
                parts: vec![(STAGE1.into(), bytes.clone())],
            })?;
        }
        let samples = LocalSamples::new(4);
        let rl_cfg = RlLearnerConfig {
            rollouts: 2,
            ..RlLearnerConfig::default()
        };
        let learner = RlLearner::new(rl_cfg, nets.control.clone(), &device, 1)?;
        let (learner, used) = rl_side(
            learner,
            nets,
            RlSchedule {
                iterations: 2,
                eval_every: 2,
                eval_episodes: 2,
                checkpoint_every: 1,
            },
            None,
            &vision,
            &weights,
            &samples,
            &Cancel::new(),
            &device,
        )?;
        assert_eq!(used, vec![1, 1]);
        assert_eq!(learner.iterations(), 2);
        let batches = samples.drain()?;
        assert_eq!(batches.len(), 2);
        for (i, b) in batches.iter().enumerate() {
            assert_eq!((b.round, b.weights_version), (i as u64, 1));
            assert_eq!(decode_shard(&b.payload).map_err(LearnError::Sim)?.len(), 2);
            let r: RlIterationReport =
                serde_json::from_slice(&b.header).map_err(|e| LearnError::Sim(e.to_string()))?;
            // Evaluated every second iteration only.
            assert_eq!(r.eval_success.is_some(), i == 1, "{r:?}");
            assert!(r.eval_success.is_none_or(|s| (0.0..=1.0).contains(&s)));
        }
        Ok(())
    }
}
