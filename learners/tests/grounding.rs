//! Few-shot grounding end to end at CI size: the networks trained on the training objects,
//! then an object they never saw added to the database, and grounded in a rendered frame
//! with no model file changed; and a toy few-shot PVN2 trained on those networks, flying
//! instructions about the held-out objects once they are in the database.

use std::path::PathBuf;
use std::sync::OnceLock;

use aviary_learners::LearnError;
use aviary_learners::grounding::grounder::{EmbeddedDatabase, ground_frames};
use aviary_learners::grounding::models::{GroundingModels, model_checksums};
use aviary_learners::grounding::region_proposals::box_iou;
use aviary_learners::grounding::training::{
    GroundingReport, GroundingTrainConfig, built_in_database, train_grounding,
};
use aviary_learners::pipeline::{Progress, Silent};
use aviary_learners::pvn::config::Pvn2TrainConfig;
use aviary_learners::runs::pvn2::{
    Pvn2EvalPolicy, eval_set, evaluate_policy, load_networks_with, train_pvn2,
};
use aviary_proto::world::LandmarkSet;
use aviary_sim::object_database::builtin::{database_phrases, landmark_entry};
use aviary_sim::render::Renderer;
use aviary_sim::render::ar::{self, ArConfig};
use aviary_sim::world::landmarks;
use aviary_sim::world::novel_objects::{is_held_out, novel_objects};
use burn::tensor::Device;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("aviary-grounding-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// A CI-sized run (about a minute on 2 cores).
fn small() -> GroundingTrainConfig {
    let mut c = GroundingTrainConfig {
        train_frames: 160,
        eval_frames: 30,
        crops_per_object: 6,
        crop_steps: 300,
        phrase_steps: 300,
        ..GroundingTrainConfig::default()
    };
    c.segmenter.steps = 200;
    c.segmenter.batch = 8;
    c
}

/// The CI-sized networks, trained once for the tests of this file.
fn trained() -> &'static (PathBuf, GroundingReport) {
    static MODELS: OnceLock<(PathBuf, GroundingReport)> = OnceLock::new();
    MODELS.get_or_init(|| {
        let out = tmp("models");
        let mut renderer = Renderer::new().unwrap_or_else(|e| panic!("renderer: {e}"));
        let report = train_grounding(&small(), &out, &mut renderer, &Device::flex(), &mut Silent)
            .unwrap_or_else(|e| panic!("training the grounding networks: {e}"));
        (out, report)
    })
}

/// Records the stages a run enters, and asks it to stop once it enters `cancel_at`.
struct Stages {
    seen: Vec<String>,
    cancel_at: Option<&'static str>,
    cancelled: bool,
}

impl Progress for Stages {
    fn stage(&mut self, name: &str, _: u64) {
        self.seen.push(name.to_string());
        self.cancelled |= self.cancel_at == Some(name);
    }
    fn update(&mut self, _: u64, _: &str) {}
    fn log(&mut self, _: &str) {}
    fn cancelled(&self) -> bool {
        self.cancelled
    }
}

/// A checkpoint's tensors by name (the file's metadata map is written in no fixed order, so
/// the files' checksums can differ where the weights do not).
fn weights(dir: &std::path::Path) -> Vec<(String, Vec<u8>)> {
    let bytes = std::fs::read(dir.join("model.safetensors")).unwrap_or_default();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap_or_else(|e| panic!("{e}"));
    let mut out: Vec<(String, Vec<u8>)> = st
        .tensors()
        .into_iter()
        .map(|(name, t)| (name, t.data().to_vec()))
        .collect();
    out.sort();
    out
}

#[test]
fn a_stopped_run_resumes_where_it_stopped_and_reports_the_same() -> Result<(), LearnError> {
    let mut cfg = GroundingTrainConfig {
        train_frames: 24,
        eval_frames: 6,
        crops_per_object: 2,
        crop_steps: 30,
        phrase_steps: 30,
        ..GroundingTrainConfig::default()
    };
    cfg.segmenter.steps = 20;
    cfg.segmenter.batch = 4;
    let mut renderer = Renderer::new().map_err(|e| LearnError::Sim(e.to_string()))?;
    let device = Device::flex();
    let whole_dir = tmp("whole");
    let whole = train_grounding(&cfg, &whole_dir, &mut renderer, &device, &mut Silent)?;

    // Stopped while the crop embedding trains: the stages before it are kept.
    let dir = tmp("stopped");
    let mut stop = Stages {
        seen: Vec::new(),
        cancel_at: Some("crops"),
        cancelled: false,
    };
    let stopped = train_grounding(&cfg, &dir, &mut renderer, &device, &mut stop);
    assert!(matches!(stopped, Err(LearnError::Cancelled)), "{stopped:?}");
    assert!(dir.join("objectness/config.json").exists());
    assert!(!dir.join("phrase_embedding").exists());

    let mut again = Stages {
        seen: Vec::new(),
        cancel_at: None,
        cancelled: false,
    };
    let resumed = train_grounding(&cfg, &dir, &mut renderer, &device, &mut again)?;
    assert_eq!(again.seen, ["phrase_embedding", "evaluation"]);
    assert_eq!(
        GroundingReport {
            seconds: whole.seconds,
            ..resumed
        },
        whole
    );
    for sub in ["objectness", "crop_embedding", "phrase_embedding"] {
        assert_eq!(
            weights(&dir.join(sub)),
            weights(&whole_dir.join(sub)),
            "{sub}"
        );
    }
    // Another config on the same directory is refused, naming it.
    let other = GroundingTrainConfig {
        seed: cfg.seed + 1,
        ..cfg.clone()
    };
    let refused = train_grounding(&other, &dir, &mut renderer, &device, &mut Silent);
    assert!(refused.is_err());
    let _ = std::fs::remove_dir_all(&whole_dir);
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

#[test]
fn an_added_object_is_grounded_without_retraining() -> Result<(), LearnError> {
    let (out, report) = trained();
    let out = out.clone();
    let mut renderer = Renderer::new().map_err(|e| LearnError::Sim(e.to_string()))?;
    println!("{}", report.markdown());
    // What the small run reaches on frames of held-out objects, added without retraining
    // (BENCHMARKS.md has the full-size run).
    assert!(report.unseen.proposal_recall >= 0.5, "{:?}", report.unseen);
    assert!(
        report.unseen.alignment_accuracy >= 0.45,
        "{:?}",
        report.unseen
    );
    assert!(report.unseen.mask_iou >= 0.5, "{:?}", report.unseen);

    let device = Device::flex();
    let models = GroundingModels::load(&out, &device)?;
    let before = model_checksums(&out)?;
    assert_eq!(before.len(), 3 * 3, "{before:?}");

    // A frame of two held-out objects, each found by its own proposal.
    let cfg = ArConfig {
        landmark_set: LandmarkSet::Unseen,
        objects: (2, 2),
        ..ArConfig::default()
    };
    let base = built_in_database(&mut renderer)?;
    let plain = EmbeddedDatabase::new(&models, &base, &device)?;
    let mut chosen = None;
    for seed in 0..200u64 {
        let s = ar::generate(&mut renderer, &cfg, 9_000 + seed)
            .map_err(|e| LearnError::Sim(e.to_string()))?;
        if s.record.objects.len() != 2 || s.record.objects.iter().any(|o| o.pixels < 200) {
            continue;
        }
        let g = ground_frames(&models, &plain, &[s.image.as_raw()], &[], &device)?;
        let separate = s.record.objects.iter().all(|o| {
            g[0].proposals
                .iter()
                .filter(|p| box_iou(p.bbox, o.bbox) >= 0.5)
                .count()
                == 1
        });
        if separate {
            chosen = Some(s);
            break;
        }
    }
    let Some(frame) = chosen else {
        panic!("no frame of two separately proposed held-out objects in 200 seeds");
    };
    let target = &frame.record.objects[0];
    let def = landmarks::find(&target.name).ok_or_else(|| LearnError::Sim("unknown".into()))?;
    let text = database_phrases(def)[0].clone();

    // Before: the database does not know the object, so no proposal is given its name.
    let grounded = |db: &EmbeddedDatabase| -> Result<_, LearnError> {
        let pr = db.reference_posteriors(&models, &[text.as_str()], &device)?;
        let refs = vec![(text.clone(), pr[0].clone())];
        Ok(ground_frames(&models, db, &[frame.image.as_raw()], &refs, &device)?.remove(0))
    };
    let g = grounded(&plain)?;
    assert!(g.box_objects.iter().all(|(name, _)| name != &target.name));

    // After adding it (rendered crops and its phrases, as a user adds an object): the
    // reference names it, and the best-aligned proposal is the object's.
    let mut db = base.clone();
    db.insert(
        landmark_entry(&mut renderer, def, false).map_err(|e| LearnError::Sim(e.to_string()))?,
    )?;
    let added = EmbeddedDatabase::new(&models, &db, &device)?;
    assert_ne!(added.snapshot, plain.snapshot);
    let g = grounded(&added)?;
    let r = &g.references[0];
    assert_eq!(r.object.0, target.name, "{text:?} read as {:?}", r.object);
    let best = r
        .best
        .ok_or_else(|| LearnError::Sim("no proposal".into()))?;
    assert!(
        box_iou(g.proposals[best].bbox, target.bbox) >= 0.5,
        "{text:?}: best box {:?}, object at {:?}, alignment {:?}",
        g.proposals[best].bbox,
        target.bbox,
        r.alignment
    );
    // The mask is highest on the object's proposal.
    let on = g.proposals[best]
        .pixels
        .iter()
        .map(|&i| r.mask[i as usize])
        .fold(0.0, f32::max);
    assert!(r.mask.iter().all(|&v| v <= on));
    assert_eq!(model_checksums(&out)?, before, "a model file changed");
    Ok(())
}

/// A toy few-shot PVN2 on the CI networks: trained on arenas of seen objects, it learns to
/// predict visitation from grounded masks alone, and flies arenas of held-out objects once
/// they are added to the database, with no network file changed.
#[test]
fn a_few_shot_pvn2_trains_and_flies_unseen_objects() -> Result<(), LearnError> {
    let (models, _) = trained();
    let before = model_checksums(models)?;
    let mut cfg: Pvn2TrainConfig = serde_json::from_value(serde_json::json!({
        "seed": 3,
        "grounding": "few-shot",
        "data": {"episodes": 48, "held_out": 8, "batch": 24, "landmarks": "seen"},
        "stage1": {
            "feature_channels": 8, "global_cells": 16, "ego_cells": 32, "embedding": 16,
            "lingunet": {"input_channels": 11, "size": 32, "levels": 4, "channels": 16,
                         "text": 16, "text_kernels": 8}
        },
        "stage1_training": {"steps": 144, "checkpoint_every": 100, "validate_every": 0},
        "stage2_training": {"steps": 200, "batch": 128},
        "eval": {"episodes": 6, "batch": 6, "references": false, "landmarks": "seen"}
    }))
    .map_err(|e| LearnError::Sim(e.to_string()))?;
    cfg.few_shot.models = Some(models.clone());
    let out = tmp("pvn2");
    let device = Device::flex();
    let report = train_pvn2(&cfg, &out, &device, &mut Silent)?;
    println!("{}", report.markdown());
    let g = report
        .grounding
        .clone()
        .ok_or_else(|| LearnError::Sim("no grounding summary".into()))?;
    // The generated instructions name 1-2 landmarks per segment; most are spotted.
    assert!(g.references_per_instruction >= 1.0, "{g:?}");
    // Learned from masks and placeholder contexts only: well below knowing nothing.
    let s1 = &report.stage1;
    assert!(
        s1.held_out_loss_nats < 0.8 * s1.uniform_loss_nats,
        "held-out {} vs uniform {}",
        s1.held_out_loss_nats,
        s1.uniform_loss_nats
    );
    assert_eq!(report.eval.all.episodes, 6);

    // The held-out objects added to the database as a user adds them; the same networks
    // fly arenas that hold only those.
    let mut renderer = Renderer::new().map_err(|e| LearnError::Sim(e.to_string()))?;
    let mut db = built_in_database(&mut renderer)?;
    for def in novel_objects().iter().filter(|d| is_held_out(d.name)) {
        db.insert(
            landmark_entry(&mut renderer, def, false)
                .map_err(|e| LearnError::Sim(e.to_string()))?,
        )?;
    }
    let (mut cfg, nets) = load_networks_with(&out, Some(&db), &device)?;
    let grounder = nets
        .grounder
        .as_ref()
        .ok_or_else(|| LearnError::Sim("no grounder".into()))?;
    assert_eq!(grounder.db.names.len(), db.len());
    cfg.eval.landmarks = LandmarkSet::Unseen;
    let set = eval_set(&cfg, 4);
    let unseen = evaluate_policy(
        &cfg,
        &mut renderer,
        &set,
        Pvn2EvalPolicy::Student(&nets),
        &device,
        &mut |_| {},
    )?;
    assert_eq!(unseen.all.episodes, 4);
    // The instructions of those arenas name held-out objects, which the database now grounds.
    let case = set.cases(0..1)?.remove(0);
    let aviary_sim::episode::Task::Arena(a) = case.episode.task() else {
        panic!("not an arena episode");
    };
    let spotted = grounder.spot(&a.instruction.text, &device)?;
    assert!(!spotted.references.is_empty(), "{:?}", a.instruction.text);
    assert_eq!(
        model_checksums(models)?,
        before,
        "a grounding network file changed"
    );
    let _ = std::fs::remove_dir_all(&out);
    Ok(())
}
