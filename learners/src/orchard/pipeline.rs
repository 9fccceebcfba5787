//! `aviary train orchard`: the whole run in resumable stages under one output directory.
//!
//! ```text
//! <out>/
//!   config.json       the run's configuration (a rerun must pass the same one)
//!   dataset/          teacher demonstrations, then DAgger aggregates (dataset.rs)
//!   segmenter/        U-Net checkpoint (with held-out IoU in its metadata)
//!   student/step-N/   resumable ResNet8 checkpoints (imitation, then DAgger)
//!   report.json       evaluation of the final student (and report.md), without wall times
//!   timing.json       wall times of the run and of its evaluation, seconds
//! ```
//! Wall times live apart from the results so that a run with `dagger.synchronous` is
//! reproduced byte for byte by `report.json`.
//! Killing the run loses at most the steps since the last checkpoint: rerunning on the same
//! directory skips finished stages and resumes the student from its newest checkpoint (the
//! shared machinery of [`crate::pipeline`]).

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use aviary_sim::render::Renderer;
use burn::module::Module;
use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use crate::LearnError;
use crate::checkpoint::{self, Architecture, CheckpointConfig};
use crate::pipeline::{Progress, RunDir, StepCheckpoints, check_cancelled};
use crate::unet::UNet;

use super::baseline::NaiveBaseline;
use super::config::OrchardTrainConfig;
use super::dagger::{LocalRollouts, RolloutHost, SamplesMessage, publication};
use super::dataset::{Dataset, decode_shard};
use super::eval::{EvalReport, PolicyFactory, evaluate};
use super::policy::{Networks, StudentPolicy, network_acts};
use super::sample::Sample;
use super::student::{HeldOut, StudentTrainer, held_out};
use super::teacher_data::{TeacherBatch, orchard_spec, record_teacher, sim_err};
use crate::runtime::cancel::Cancel;
use crate::runtime::samples::{LocalSamples, SampleBatch, SampleChannel};
use crate::runtime::weights::{LocalWeights, WeightChannel};
use crate::runtime::worker::WorkerReport;
use crate::segmenter::{iou, predict_masks, train_segmenter};
use crate::tensors::ImageSize;
use crate::tensors::weights_to_bytes;

/// What a finished run reports (`<out>/report.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainReport {
    /// Teacher episodes and how many reached the fruit.
    pub teacher_episodes: usize,
    /// Teacher successes.
    pub teacher_successes: usize,
    /// Samples in the dataset at the end (teacher + DAgger).
    pub samples: usize,
    /// DAgger rounds flown.
    pub dagger_rounds: usize,
    /// Segmenter IoU on held-out frames.
    pub segmenter_iou: Option<f64>,
    /// Student on held-out teacher frames, with the segmenter's masks.
    pub held_out: HeldOut,
    /// Closed-loop evaluation of the final student.
    pub eval: EvalReport,
    /// Student optimizer steps.
    pub steps: u64,
    /// Wall time of this invocation, seconds (a resumed run counts only its own part; in
    /// `timing.json`, not `report.json`).
    #[serde(default)]
    pub seconds: f64,
}

/// Wall times of a run (`<out>/timing.json`), seconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RunTiming {
    /// The whole invocation (a resumed run counts only its own part).
    pub seconds: f64,
    /// The closed-loop evaluation.
    pub eval_seconds: f64,
}

/// Writes `report.json` (and `report.md`) without the wall times, and `timing.json` with
/// them.
fn write_report(run: &RunDir, report: &TrainReport) -> Result<(), LearnError> {
    let data = |e: serde_json::Error| LearnError::Data {
        path: run.path("report.json").display().to_string(),
        problem: e.to_string(),
    };
    let mut results = serde_json::to_value(report).map_err(data)?;
    if let Some(o) = results.as_object_mut() {
        o.remove("seconds");
        if let Some(e) = o.get_mut("eval").and_then(|e| e.as_object_mut()) {
            e.remove("seconds");
        }
    }
    run.write_report(&results, &report.eval.markdown())?;
    let timing = RunTiming {
        seconds: report.seconds,
        eval_seconds: report.eval.seconds,
    };
    let json = serde_json::to_vec_pretty(&timing).map_err(data)?;
    crate::pipeline::write_atomic(&run.path("timing.json"), &json)
}

impl TrainReport {
    /// The report's headline numbers as `(metric name, value)`: closed-loop success per
    /// scenario, held-out cross-entropy (nats), and segmenter IoU and 1.5 s waypoint error
    /// (metres) where measured. Local and remote jobs report the same names.
    pub fn final_metrics(&self) -> Vec<(&'static str, f64)> {
        let e = &self.eval;
        let mut out = vec![
            ("eval/success_head_on", e.head_on.success_rate),
            ("eval/success_hidden", e.hidden.success_rate),
            ("eval/success_overall", e.overall.success_rate),
            (
                "eval/held_out_cross_entropy_nats",
                self.held_out.cross_entropy,
            ),
        ];
        if let Some(iou) = self.segmenter_iou {
            out.push(("eval/segmenter_iou", iou));
        }
        if let Some(last) = self.held_out.waypoint_error_m.last() {
            out.push(("eval/waypoint_error_1_5s_m", *last));
        }
        out
    }
}

/// Whether a teacher episode's seed is held out for validation.
pub fn held_out_seed(seed: u64, fraction: f64) -> bool {
    (seed as f64 * 0.618_033_988_749_895).fract() < fraction
}

fn teacher_seed(cfg: &OrchardTrainConfig, i: usize) -> u64 {
    cfg.seed.wrapping_mul(1_000_000) + i as u64
}

/// Loads the trained segmenter of `dir` onto `device`.
pub fn load_segmenter(
    dir: &Path,
    cfg: &OrchardTrainConfig,
    device: &Device,
) -> Result<UNet, LearnError> {
    checkpoint::load_weights(dir, cfg.segmenter.model.init(device), false)
}

/// The networks of a training output directory (its newest student checkpoint).
pub fn load_networks(
    out: &Path,
    device: &Device,
) -> Result<(OrchardTrainConfig, Networks, u64), LearnError> {
    let cfg = read_config(out)?;
    let seg = load_segmenter(&out.join("segmenter"), &cfg, device)?;
    let latest =
        checkpoint::latest(&out.join("student")).ok_or_else(|| LearnError::Checkpoint {
            path: out.join("student").display().to_string(),
            problem: "has no student checkpoint (train first)".into(),
        })?;
    let ck = checkpoint::load_config(&latest)?;
    let bins = ck.bins.clone().unwrap_or_else(|| cfg.student.bins.clone());
    let student = checkpoint::load_weights(&latest, cfg.student.model.init(device), false)?;
    Ok((
        cfg.clone(),
        Networks {
            segmenter: seg,
            student,
            bins,
            size: cfg.render_size(),
            factor: cfg.downsample,
        },
        ck.step,
    ))
}

/// The configuration a run in `out` was started with.
pub fn read_config(out: &Path) -> Result<OrchardTrainConfig, LearnError> {
    RunDir::existing(out)?.read_config()
}

/// Flies the student on `n` head-on and `n` hidden evaluation episodes and returns their
/// records (what jobs log as episodes).
pub fn record_student_episodes(
    cfg: &OrchardTrainConfig,
    nets: &Networks,
    n: usize,
    device: &Device,
) -> Result<Vec<aviary_proto::EpisodeRecord>, LearnError> {
    let mut renderer = Renderer::new().map_err(sim_err)?;
    let specs: Vec<_> = (0..n as u64)
        .flat_map(|i| {
            [
                orchard_spec(
                    aviary_proto::OrchardScenario::HeadOn,
                    super::eval::eval_seed(aviary_proto::OrchardScenario::HeadOn, i),
                ),
                orchard_spec(
                    aviary_proto::OrchardScenario::Hidden,
                    super::eval::eval_seed(aviary_proto::OrchardScenario::Hidden, i),
                ),
            ]
        })
        .collect();
    let mut make =
        |k: usize| -> Result<Box<dyn aviary_sim::episode::vision::BatchImagePolicy>, LearnError> {
            Ok(Box::new(StudentPolicy::new(
                nets.clone(),
                cfg.policy.clone(),
                device.clone(),
                k,
            )))
        };
    super::eval::fly_records(
        &mut renderer,
        &specs,
        &cfg.vision,
        cfg.eval.batch,
        &mut make,
    )
}

/// Which policy an evaluation flies.
#[derive(Debug, Clone, Copy)]
pub enum EvalPolicy<'a> {
    /// The trained student (U-Net + ResNet8 with the failsafes).
    Student(&'a Networks),
    /// The naive baseline: fly at the last mask centroid.
    Baseline,
    /// The privileged searching DDP teacher the student imitates: its upper bound.
    Teacher,
}

/// Evaluates a policy in closed loop.
pub fn evaluate_policy(
    cfg: &OrchardTrainConfig,
    renderer: &mut Renderer,
    policy: EvalPolicy<'_>,
    label: &str,
    device: &Device,
) -> Result<EvalReport, LearnError> {
    type Boxed = Box<dyn aviary_sim::episode::vision::BatchImagePolicy>;
    let mut make: Box<PolicyFactory<'_>> = match policy {
        EvalPolicy::Student(n) => Box::new(move |k| {
            Ok(Box::new(StudentPolicy::new(
                n.clone(),
                cfg.policy.clone(),
                device.clone(),
                k,
            )) as Boxed)
        }),
        EvalPolicy::Baseline => {
            Box::new(|k| Ok(Box::new(NaiveBaseline::new(cfg.vision.intrinsics, k)) as Boxed))
        }
        EvalPolicy::Teacher => {
            Box::new(|k| Ok(Box::new(TeacherBatch::new(k, &cfg.teacher.teacher, 0)) as Boxed))
        }
    };
    evaluate(renderer, &cfg.eval, &cfg.vision, label, make.as_mut())
}

fn split(samples: Vec<Sample>, fraction: f64) -> (Vec<Sample>, Vec<Sample>) {
    samples
        .into_iter()
        .partition(|s| !held_out_seed(s.seed, fraction))
}

/// Step 1: teacher demonstrations into `dataset`, one shard per rendered batch (a rerun
/// records only the missing batches). Returns the teacher's episodes and successes.
fn record_demonstrations(
    cfg: &OrchardTrainConfig,
    dataset: &mut Dataset,
    renderer: &mut Renderer,
    progress: &mut dyn Progress,
) -> Result<(usize, usize), LearnError> {
    let teacher_shards = |d: &Dataset| {
        d.index()
            .shards
            .iter()
            .filter(|s| s.source == "teacher")
            .count()
    };
    let batch = cfg.teacher.batch;
    let total_batches = cfg.teacher.episodes.div_ceil(batch);
    progress.stage("teacher demonstrations", cfg.teacher.episodes as u64);
    while teacher_shards(dataset) < total_batches {
        check_cancelled(progress)?;
        let b = teacher_shards(dataset);
        let range = b * batch..((b + 1) * batch).min(cfg.teacher.episodes);
        let specs: Vec<_> = range
            .map(|i| orchard_spec(cfg.teacher.scenarios.scenario(i), teacher_seed(cfg, i)))
            .collect();
        let r = record_teacher(
            renderer,
            &specs,
            &cfg.vision,
            &cfg.teacher.teacher,
            cfg.teacher.record_every,
        )?;
        dataset.append(&r.samples, "teacher", r.episodes, r.successes)?;
        progress.update(
            ((b + 1) * batch).min(cfg.teacher.episodes) as u64,
            &format!("{} samples", dataset.index().samples()),
        );
    }
    let (episodes, successes) = dataset
        .index()
        .shards
        .iter()
        .filter(|s| s.source == "teacher")
        .fold((0, 0), |(e, s), x| (e + x.episodes, s + x.successes));
    progress.log(&format!(
        "teacher: {successes}/{episodes} episodes reached the fruit, {} samples",
        dataset.index().samples()
    ));
    Ok((episodes, successes))
}

/// Step 2: the segmenter (loaded when a previous run trained it), with its held-out IoU.
fn segmenter_stage(
    run: &RunDir,
    cfg: &OrchardTrainConfig,
    train: &[Sample],
    val: &[Sample],
    device: &Device,
    progress: &mut dyn Progress,
) -> Result<(UNet, Option<f64>), LearnError> {
    let size = cfg.render_size();
    run.stage(
        "segmenter",
        cfg.segmenter.steps as u64,
        progress,
        |dir| {
            let ck = checkpoint::load_config(dir)?;
            let iou = ck.metadata.get("held_out_iou").and_then(|v| v.as_f64());
            Ok((load_segmenter(dir, cfg, device)?, iou))
        },
        |dir, progress| {
            let (model, loss) = train_segmenter(
                &cfg.segmenter,
                train,
                size,
                cfg.seed,
                device,
                &mut |s, l| progress.update(s as u64, &format!("loss {l:.4}")),
            )?;
            let model = model.valid();
            let v = iou(&model, val, size, device)?;
            let mut ck = CheckpointConfig::new(
                Architecture::of(&cfg.segmenter.model)?,
                cfg.segmenter.steps as u64,
            );
            ck.metadata = serde_json::json!({"held_out_iou": v, "final_loss": loss, "held_out_frames": val.len()});
            checkpoint::save(dir, &ck, &model, None)?;
            progress.log(&match v {
                Some(iou) => format!("segmenter: held-out IoU {iou:.3} on {} frames", val.len()),
                None => "segmenter: held-out IoU not measured (no held-out frames)".to_string(),
            });
            Ok((model, v))
        },
    )
}

/// Saves a student step checkpoint (with its held-out numbers once known).
type SaveStudent<'a> = dyn Fn(&StudentTrainer, Option<&HeldOut>) -> Result<(), LearnError> + 'a;

/// Step 3: imitation of the teacher up to `cfg.student.steps`.
fn imitate(
    cfg: &OrchardTrainConfig,
    trainer: &mut StudentTrainer,
    student_train: &[Sample],
    save: &SaveStudent<'_>,
    progress: &mut dyn Progress,
) -> Result<(), LearnError> {
    let imitation_end = cfg.student.steps as u64;
    if trainer.step < imitation_end {
        progress.stage("student imitation", imitation_end);
        while trainer.step < imitation_end {
            if progress.cancelled() {
                save(trainer, None)?;
                return Err(LearnError::Cancelled);
            }
            let report = trainer.step.is_multiple_of(100);
            if let Some(l) = trainer.train_step(student_train, report)? {
                progress.update(trainer.step, &format!("cross-entropy {l:.3}"));
                progress.metric("train/cross_entropy", trainer.step, f64::from(l));
            }
            if trainer
                .step
                .is_multiple_of(cfg.student.checkpoint_every as u64)
                || trainer.step == imitation_end
            {
                save(trainer, None)?;
            }
        }
    }
    Ok(())
}

/// DAgger rounds the sample channel holds before the worker waits for the learner (which
/// takes every queued round between its steps, so the worker rarely waits).
const SAMPLE_QUEUE_ROUNDS: usize = 4;

/// What DAgger adds to: the dataset, the aggregate of relevant DAgger samples and the count
/// of rounds so far (restored from the dataset on a rerun).
struct Aggregate<'a> {
    dataset: &'a mut Dataset,
    samples: Vec<Sample>,
    rounds: usize,
}

/// Where DAgger's side effects go: student checkpoints, progress, and the host of its
/// rollouts.
struct DaggerIo<'a, 'b> {
    save: &'a SaveStudent<'b>,
    progress: &'a mut dyn Progress,
    host: &'a dyn RolloutHost,
}

/// Adds one DAgger round to the dataset and the aggregate (logged, with its success rate
/// as a metric at the learner's `step`).
fn absorb_round(
    batch: SampleBatch,
    size: ImageSize,
    step: u64,
    agg: &mut Aggregate<'_>,
    progress: &mut dyn Progress,
) -> Result<(), LearnError> {
    let m = SamplesMessage::from_batch(batch)?;
    let h = &m.header;
    let kept = decode_shard(&m.shard, size).map_err(LearnError::Sim)?;
    progress.log(&format!(
        "dagger round {}: weights v{}, {}/{} successes, {} of {} states beyond epsilon {:.3} m",
        m.round,
        m.weights_version,
        h.successes,
        h.episodes,
        kept.len(),
        h.visited,
        h.epsilon_m
    ));
    agg.dataset.append(
        &kept,
        &format!("dagger-{}", m.round),
        h.episodes,
        h.successes,
    )?;
    progress.metric(
        "dagger/success_rate",
        step,
        h.successes as f64 / h.episodes.max(1) as f64,
    );
    agg.samples.extend(kept);
    agg.rounds += 1;
    Ok(())
}

/// Waits for the next round on `samples`: `None` when the run is cancelled or the worker
/// stopped first (its result says why).
fn next_round(
    samples: &dyn SampleChannel,
    worker: &std::thread::JoinHandle<Result<WorkerReport, LearnError>>,
    progress: &mut dyn Progress,
) -> Result<Option<SampleBatch>, LearnError> {
    loop {
        if let Some(b) = samples.recv_timeout(ROUND_POLL)? {
            return Ok(Some(b));
        }
        if progress.cancelled() || worker.is_finished() {
            return Ok(None);
        }
    }
}

/// How often a synchronous learner waiting for its round checks for cancellation.
const ROUND_POLL: std::time::Duration = std::time::Duration::from_millis(200);

/// Step 4: DAgger up to `cfg.student.steps + cfg.dagger.learner_steps`: a rollout worker
/// flies the newest published student while this thread trains on the teacher's frames
/// mixed with the aggregate. Asynchronous by default (rounds join the aggregate whenever
/// they arrive); with `dagger.synchronous`, round k joins exactly when version k + 1 is
/// published, so the run does not depend on timing.
fn dagger(
    cfg: &OrchardTrainConfig,
    trainer: &mut StudentTrainer,
    segmenter: &UNet,
    student_train: &[Sample],
    agg: &mut Aggregate<'_>,
    io: DaggerIo<'_, '_>,
) -> Result<(), LearnError> {
    let DaggerIo {
        save,
        progress,
        host,
    } = io;
    let size = cfg.render_size();
    let start = cfg.student.steps as u64;
    let end = start + cfg.dagger.learner_steps as u64;
    let sync = cfg.dagger.synchronous;
    let every = cfg.dagger.publish_every as u64;
    if trainer.step < end {
        progress.stage("dagger", end);
        let weights = Arc::new(LocalWeights::new());
        let samples = Arc::new(LocalSamples::new(SAMPLE_QUEUE_ROUNDS));
        let cancel = Cancel::new();
        let seg_bytes = Arc::new(weights_to_bytes(segmenter)?);
        let mut version = 0u64;
        let publish = |t: &StudentTrainer, version: u64| -> Result<(), LearnError> {
            let student = Arc::new(weights_to_bytes(&t.inference())?);
            weights.publish(publication(version, t.step, seg_bytes.clone(), student))?;
            Ok(())
        };
        publish(trainer, version)?;
        // Rounds owed to the learner for versions it published, and how long it waited for
        // them (synchronous mode: the interleaving's cost over asynchronous DAgger).
        let mut owed = 1usize;
        let mut learner_waited_s = 0.0f64;
        let stage_start = Instant::now();
        let first_round = agg.rounds as u64;
        let handle = host.start(
            cfg,
            weights.clone(),
            samples.clone(),
            cancel.clone(),
            first_round,
        );
        let worker_result = (|| -> Result<(), LearnError> {
            while trainer.step < end {
                if !sync {
                    for batch in samples.drain()? {
                        absorb_round(batch, size, trainer.step, agg, progress)?;
                    }
                }
                if handle.is_finished() || progress.cancelled() {
                    break;
                }
                let report = trainer.step.is_multiple_of(100);
                let rate = super::lr_schedule::half_cosine(
                    cfg.dagger.learning_rate,
                    cfg.dagger.final_learning_rate,
                    trainer.step.saturating_sub(start),
                    cfg.dagger.learner_steps as u64,
                );
                let loss = trainer.train_step_mixed(
                    student_train,
                    &agg.samples,
                    cfg.dagger.aggregate_fraction,
                    rate,
                    report,
                )?;
                if let Some(l) = loss {
                    progress.update(
                        trainer.step,
                        &format!(
                            "cross-entropy {l:.3}, {} aggregated samples",
                            agg.samples.len()
                        ),
                    );
                    progress.metric("train/cross_entropy", trainer.step, f64::from(l));
                }
                if trainer.step.is_multiple_of(every) {
                    if sync {
                        let t = Instant::now();
                        let next = next_round(samples.as_ref(), &handle, progress)?;
                        learner_waited_s += t.elapsed().as_secs_f64();
                        let Some(batch) = next else {
                            break;
                        };
                        owed -= 1;
                        absorb_round(batch, size, trainer.step, agg, progress)?;
                    }
                    if !sync || trainer.step < end {
                        version += 1;
                        publish(trainer, version)?;
                        owed += 1;
                    }
                }
                if trainer
                    .step
                    .is_multiple_of(cfg.student.checkpoint_every as u64)
                    || trainer.step == end
                {
                    save(trainer, None)?;
                }
            }
            // A synchronous run ends with the round of its last version, whatever the timing.
            if sync && owed > 0 && trainer.step == end {
                let t = Instant::now();
                let next = next_round(samples.as_ref(), &handle, progress)?;
                learner_waited_s += t.elapsed().as_secs_f64();
                if let Some(batch) = next {
                    absorb_round(batch, size, trainer.step, agg, progress)?;
                }
            }
            Ok(())
        })();
        cancel.cancel();
        if progress.cancelled() {
            save(trainer, None)?;
            return Err(LearnError::Cancelled);
        }
        let worker = handle
            .join()
            .map_err(|_| LearnError::Sim("the rollout worker panicked".into()))?;
        worker_result?;
        let report = worker?;
        progress.log(&format!(
            "rollout worker: {} rounds with {} weight versions, {:.0} s flying, {:.0} s waiting; learner: {:.0} s of {:.0} s waiting for rounds",
            report.rounds,
            report.loads,
            report.flying_s,
            report.waiting_s,
            learner_waited_s,
            stage_start.elapsed().as_secs_f64()
        ));
        // The round that was in flight when an asynchronous learner finished.
        for batch in samples.drain()? {
            absorb_round(batch, size, trainer.step, agg, progress)?;
        }
        save(trainer, None)?;
    }

    Ok(())
}

/// Runs (or resumes) a whole training run into `out`, DAgger's rollouts in this process.
pub fn train_orchard(
    cfg: &OrchardTrainConfig,
    out: &Path,
    device: &Device,
    progress: &mut dyn Progress,
) -> Result<TrainReport, LearnError> {
    train_orchard_with(cfg, out, device, progress, &LocalRollouts)
}

/// [`train_orchard`] with DAgger's rollouts started by `host` (e.g. actors on a cluster).
pub fn train_orchard_with(
    cfg: &OrchardTrainConfig,
    out: &Path,
    device: &Device,
    progress: &mut dyn Progress,
    host: &dyn RolloutHost,
) -> Result<TrainReport, LearnError> {
    cfg.validate()?;
    let t0 = Instant::now();
    let run = RunDir::open(out, cfg)?;
    let size = cfg.render_size();
    let factor = cfg.downsample;
    let mut renderer = Renderer::new().map_err(sim_err)?;

    // 1. Teacher demonstrations.
    let mut dataset = Dataset::open_or_create(&run.path("dataset"), size)?;
    let (teacher_episodes, teacher_successes) =
        record_demonstrations(cfg, &mut dataset, &mut renderer, progress)?;
    let frac = cfg.student.held_out_fraction;
    let mut teacher = Vec::new();
    for (i, s) in dataset.index().shards.clone().iter().enumerate() {
        if s.source == "teacher" {
            teacher.extend(dataset.read_shard(i)?);
        }
    }
    let (train, val) = split(teacher, frac);
    // The student learns only from frames where its output flies (see `network_acts`).
    let relevant = |s: &Sample| network_acts(&cfg.policy, &s.mask, s.seen);
    let student_train: Vec<Sample> = train.iter().filter(|s| relevant(s)).cloned().collect();
    progress.log(&format!(
        "student: {} of {} training frames are ones where the network flies",
        student_train.len(),
        train.len()
    ));

    // 2. Segmenter.
    let plain = device.clone();
    let (segmenter, seg_iou) = segmenter_stage(&run, cfg, &train, &val, device, progress)?;
    let val_masks = predict_masks(&segmenter, &val, size, &plain)?;

    // 3. Imitation, then 4. DAgger, on one resumable student.
    let steps = StepCheckpoints::new(&run.path("student"));
    let mut trainer = match steps.latest() {
        Some(dir) => {
            let t = StudentTrainer::resume(&dir, &cfg.student, size, factor, cfg.seed, device)?;
            progress.log(&format!("resuming the student at step {}", t.step));
            t
        }
        None => StudentTrainer::new(&cfg.student, size, factor, cfg.seed, device),
    };
    // DAgger samples recorded before a restart join the aggregate again.
    let mut agg = Aggregate {
        dataset: &mut dataset,
        samples: Vec::new(),
        rounds: 0,
    };
    for (i, s) in agg.dataset.index().shards.clone().iter().enumerate() {
        if s.source.starts_with("dagger") {
            let kept = agg
                .dataset
                .read_shard(i)?
                .into_iter()
                .filter(|s| relevant(s));
            agg.samples.extend(kept);
            agg.rounds += 1;
        }
    }
    let save = |t: &StudentTrainer, ho: Option<&HeldOut>| -> Result<(), LearnError> {
        steps.save(t.step, |dir| {
            t.save(dir, serde_json::json!({"held_out": ho}))
        })
    };
    imitate(cfg, &mut trainer, &student_train, &save, progress)?;
    dagger(
        cfg,
        &mut trainer,
        &segmenter,
        &student_train,
        &mut agg,
        DaggerIo {
            save: &save,
            progress,
            host,
        },
    )?;
    let dagger_rounds = agg.rounds;

    // 5. Evaluation.
    let student = trainer.inference();
    let ho = held_out(
        &student,
        &val,
        &val_masks,
        &cfg.student,
        size,
        factor,
        &plain,
    )?;
    save(&trainer, Some(&ho))?;
    let nets = Networks {
        segmenter,
        student,
        bins: cfg.student.bins.clone(),
        size,
        factor,
    };
    progress.stage("evaluation", 1);
    let mut eval = evaluate_policy(
        cfg,
        &mut renderer,
        EvalPolicy::Student(&nets),
        "student",
        &plain,
    )?;
    eval.waypoint_error_cm = Some(ho.waypoint_error_m.map(|m| 100.0 * m));
    progress.update(1, "done");
    let report = TrainReport {
        teacher_episodes,
        teacher_successes,
        samples: dataset.index().samples(),
        dagger_rounds,
        segmenter_iou: seg_iou,
        held_out: ho,
        eval,
        steps: trainer.step,
        seconds: t0.elapsed().as_secs_f64(),
    };
    write_report(&run, &report)?;
    Ok(report)
}
