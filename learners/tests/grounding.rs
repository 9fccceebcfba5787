//! Few-shot grounding end to end at CI size: the networks trained on the training objects,
//! then an object they never saw added to the database, and grounded in a rendered frame
//! with no model file changed.

use std::path::PathBuf;

use aviary_learners::LearnError;
use aviary_learners::grounding::grounder::{EmbeddedDatabase, ground_frames};
use aviary_learners::grounding::models::{GroundingModels, model_checksums};
use aviary_learners::grounding::region_proposals::box_iou;
use aviary_learners::grounding::training::{
    GroundingTrainConfig, built_in_database, train_grounding,
};
use aviary_learners::pipeline::Silent;
use aviary_proto::world::LandmarkSet;
use aviary_sim::object_database::builtin::{database_phrases, landmark_entry};
use aviary_sim::render::Renderer;
use aviary_sim::render::ar::{self, ArConfig};
use aviary_sim::world::landmarks;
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

#[test]
fn an_added_object_is_grounded_without_retraining() -> Result<(), LearnError> {
    let out = tmp("added");
    let mut renderer = Renderer::new().map_err(|e| LearnError::Sim(e.to_string()))?;
    let report = train_grounding(&small(), &out, &mut renderer, &Device::flex(), &mut Silent)?;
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
    let _ = std::fs::remove_dir_all(&out);
    Ok(())
}
