//! Few-shot grounding over HTTP: a toy `grounding` job (`examples/jobs/grounding-toy.json`)
//! trains the networks on a server whose database holds only the built-in objects, so the
//! held-out objects of its evaluation are not asked about. The held-out objects are then
//! POSTed (crops rendered as a user's photos would be, plus their phrases), and a second job
//! evaluates the first job's networks unchanged (`start_from`): it grounds the new objects,
//! names the new database snapshot, reports the same network checksums, and its episode log
//! carries the grounding channels.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::Cursor;

use aviary_sim::object_database::builtin::landmark_entry;
use aviary_sim::render::Renderer;
use aviary_sim::world::novel_objects::{is_held_out, novel_objects};
use aviary_tests::multipart::form;
use aviary_tests::python::workspace_root;
use aviary_tests::server::{Server, request, result_report as report};

const TOKEN: &str = "test-token-grounding-0123";

#[test]
fn an_object_added_over_http_is_grounded_by_the_next_evaluation() {
    let dir = std::env::temp_dir().join(format!("aviary-e2e-grounding-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let server = Server::start(&dir, TOKEN, &[]);
    let preset =
        std::fs::read_to_string(workspace_root().join("examples/jobs/grounding-toy.json")).unwrap();
    let mut spec: serde_json::Value = serde_json::from_str(&preset).unwrap();
    spec["job_id"] = "grounding-toy".into();
    let events = server.run_job(&spec);
    let stages: Vec<&str> = events
        .iter()
        .filter(|e| e.data["type"] == "stage")
        .filter_map(|e| e.data["stage"].as_str())
        .collect();
    for s in ["objectness", "crop_embedding", "phrase_embedding"] {
        assert!(stages.contains(&s), "stages {stages:?}");
    }
    let first = report(&events);
    // The built-in database holds none of the held-out objects: nothing to ask about.
    assert_eq!(first["frames"]["objects"], 0, "{first}");
    assert!(first["frames"]["not_in_database"].as_u64().unwrap() > 0);
    assert!(first["added_objects"].as_array().unwrap().is_empty());

    // Add the held-out objects as a user would: five crops and the phrases of each.
    let mut renderer = Renderer::new().unwrap();
    let held: Vec<_> = novel_objects()
        .iter()
        .filter(|d| is_held_out(d.name))
        .collect();
    for def in &held {
        let e = landmark_entry(&mut renderer, def, false).unwrap();
        let pngs: Vec<(&str, Vec<u8>)> = e
            .images()
            .iter()
            .map(|img| {
                let mut buf = Cursor::new(Vec::new());
                img.write_to(&mut buf, image::ImageFormat::Png).unwrap();
                ("image", buf.into_inner())
            })
            .collect();
        let mut fields = vec![("name", def.name)];
        fields.extend(e.phrases().iter().map(|p| ("phrase", p.as_str())));
        let (body, ct) = form(&fields, &pngs);
        let r = request(
            &server.addr,
            "POST",
            "/v1/objects",
            Some(TOKEN),
            &[("Content-Type", &ct)],
            Some(&body),
        );
        assert_eq!(
            r.status,
            201,
            "{}: {}",
            def.name,
            String::from_utf8_lossy(&r.body)
        );
    }

    // The next evaluation, of the same networks, grounds them.
    let spec = serde_json::json!({
        "kind": "grounding",
        "job_id": "grounding-after-adding",
        "seed": 1,
        "start_from": "grounding-toy",
        "config": {"landmarks": "unseen", "eval_frames": 30, "flights": 2},
    });
    let events = server.run_job(&spec);
    let second = report(&events);
    assert_eq!(
        second["model_checksums"], first["model_checksums"],
        "the networks changed"
    );
    assert_eq!(second["models_job"], "grounding-toy");
    assert_ne!(second["database_snapshot"], first["database_snapshot"]);
    assert_eq!(
        second["added_objects"].as_array().unwrap().len(),
        held.len()
    );
    let frames = &second["frames"];
    println!("frames {frames}\nflights {}", second["flights"]);
    assert!(frames["objects"].as_u64().unwrap() >= 20, "{frames}");
    assert_eq!(frames["not_in_database"], 0, "{frames}");
    // The toy networks find and ground most held-out objects (the full-size run's numbers
    // are in BENCHMARKS.md).
    assert!(
        frames["alignment_accuracy"].as_f64().unwrap() >= 0.35,
        "{frames}"
    );
    assert!(second.get("training").is_none());
    let metric = |name: &str| {
        events
            .iter()
            .filter(|e| e.data["type"] == "metric" && e.data["name"] == name)
            .filter_map(|e| e.data["value"].as_f64())
            .next_back()
    };
    for name in [
        "eval/proposal_recall",
        "eval/alignment_accuracy",
        "flights/reference_accuracy",
    ] {
        assert!(metric(name).is_some_and(f64::is_finite), "no metric {name}");
    }
    let flown = second["flown"].as_array().unwrap();
    assert_eq!(flown.len(), 2);
    assert!(
        flown
            .iter()
            .any(|f| !f["references"].as_array().unwrap().is_empty()),
        "no reference spotted in {flown:?}"
    );

    // Its episode log carries the grounding channels, one message per grounded step.
    let ep = server.request("GET", "/v1/jobs/grounding-after-adding/episodes/0", None);
    assert_eq!(ep.status, 200);
    let file = dir.join("episode-0.mcap");
    std::fs::write(&file, &ep.body).unwrap();
    let log = aviary_server::episode_log::read_mcap(&file).unwrap();
    aviary_tests::episode_log::check_episode_log(&log, "arena-cage");
    let masks = &log.channels["/grounding/masks"];
    assert_eq!(masks.schema, "foxglove.CompressedImage");
    assert!(masks.messages > 0);
    assert_eq!(log.channels["/grounding/map"].schema, "foxglove.Grid");
    assert_eq!(log.channels["/grounding/map"].messages, masks.messages);
    assert_eq!(
        log.channels["/grounding/references"].messages,
        masks.messages
    );
    drop(server);
    let _ = std::fs::remove_dir_all(&dir);
}
