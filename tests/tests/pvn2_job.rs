//! A `pvn2-supervised` job end to end over HTTP: the toy preset (`examples/jobs/pvn2-toy.json`)
//! is submitted to a real `aviary serve`, followed over SSE to `succeeded` (its stages, Stage
//! 1's losses and EMD and the evaluation arrive as events), then both stages' checkpoints are
//! downloaded and loaded (Stage 1 with its vocabulary) and an episode log is downloaded and
//! checked for the predicted visitation channels. Then a `pvn2-sureal` job continues from
//! it (`start_from`): SuReAL with its RL metrics, its reward channels and its checkpoints;
//! and `pvn2-eval` jobs fly the trained job on an instruction file sent over HTTP.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use aviary_learners::pvn::stage1::load_stage1;
use aviary_learners::runs::pvn2::load_control;
use aviary_tests::python::workspace_root;
use aviary_tests::server::{Server, follow_sse, result_report};

const TOKEN: &str = "test-token-pvn2-0123456789";

/// Downloads checkpoint `name` of `job` (every file it lists) into `local`.
fn download_checkpoint(
    server: &Server,
    cks: &serde_json::Value,
    job: &str,
    name: &str,
    local: &std::path::Path,
) {
    std::fs::create_dir_all(local).unwrap();
    let info = cks
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["name"] == name)
        .unwrap_or_else(|| panic!("no checkpoint {name} in {cks}"));
    for f in info["files"].as_array().unwrap() {
        let f = f.as_str().unwrap();
        let r = server.request(
            "GET",
            &format!("/v1/jobs/{job}/checkpoints/{name}?file={f}"),
            None,
        );
        assert_eq!(r.status, 200, "{name}/{f}");
        std::fs::write(local.join(f), &r.body).unwrap();
    }
}

/// The checkpoint names of `job`, and the listing.
fn checkpoints(server: &Server, job: &str) -> (Vec<String>, serde_json::Value) {
    let cks = server
        .request("GET", &format!("/v1/jobs/{job}/checkpoints"), None)
        .json();
    let names = cks
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|c| c["name"].as_str().map(str::to_owned))
        .collect();
    (names, cks)
}

#[test]
fn the_toy_pvn2_preset_trains_over_http_with_checkpoints_and_visitation_logs() {
    let dir = std::env::temp_dir().join(format!("aviary-e2e-pvn2-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let server = Server::start(&dir, TOKEN, &[]);
    let preset =
        std::fs::read_to_string(workspace_root().join("examples/jobs/pvn2-toy.json")).unwrap();
    let mut spec: serde_json::Value = serde_json::from_str(&preset).unwrap();
    spec["job_id"] = "pvn2-toy".into();
    // Submitted, followed to its end, queued -> running -> succeeded.
    let events = server.run_job(&spec);
    let stages: Vec<&str> = events
        .iter()
        .filter(|e| e.data["type"] == "stage")
        .filter_map(|e| e.data["stage"].as_str())
        .collect();
    for s in ["oracle flights", "stage 1", "stage2", "evaluation"] {
        assert!(stages.contains(&s), "stages {stages:?}");
    }
    let metric = |name: &str| {
        events
            .iter()
            .filter(|e| e.data["type"] == "metric" && e.data["name"] == name)
            .filter_map(|e| e.data["value"].as_f64())
            .next_back()
    };
    for name in [
        "stage1/loss_nats",
        "stage1/held_out_loss_nats",
        "stage1/trajectory_emd_m",
        "stage2/bc_loss",
        "eval/success_rate",
        "eval/emd_m",
        "oracle/success_rate",
        "baseline/success_rate",
    ] {
        assert!(metric(name).is_some_and(f64::is_finite), "no metric {name}");
    }
    let result = events
        .iter()
        .find(|e| e.data["type"] == "result")
        .expect("a result event");
    assert!(result.data["report"]["eval"]["success_rate"].is_number());

    // Both stages' checkpoints download and load; Stage 1 carries its vocabulary.
    let (names, cks) = checkpoints(&server, "pvn2-toy");
    let stage1 = names
        .iter()
        .rev()
        .find(|n| n.starts_with("stage1-step-"))
        .unwrap_or_else(|| panic!("no stage1 checkpoint in {names:?}"));
    assert!(names.iter().any(|n| n == "stage2"), "{names:?}");
    let device = burn::tensor::Device::flex();
    for name in [stage1.as_str(), "stage2"] {
        let local = dir.join("download").join(name);
        download_checkpoint(&server, &cks, "pvn2-toy", name, &local);
        if name == "stage2" {
            load_control(&local, &device).unwrap();
        } else {
            let (_, _, vocab, step) = load_stage1(&local, &device).unwrap();
            assert!(
                vocab.len() > 10 && step > 0,
                "{} words, step {step}",
                vocab.len()
            );
        }
    }

    // An episode log carries the predicted distributions as map layers, one per step.
    let ep = server.request("GET", "/v1/jobs/pvn2-toy/episodes/0", None);
    assert_eq!(ep.status, 200);
    let file = dir.join("episode-0.mcap");
    std::fs::write(&file, &ep.body).unwrap();
    let log = aviary_server::episode_log::read_mcap(&file).unwrap();
    aviary_tests::episode_log::check_episode_log(&log, "arena-cage");
    let actions = log.channels["/actions"].messages;
    for topic in ["/pvn/visitation", "/pvn/goal"] {
        let c = &log.channels[topic];
        assert_eq!(c.schema, "foxglove.Grid", "{topic}");
        assert_eq!(c.messages, actions, "{topic}: one map per action step");
    }

    let training_report = result.data["report"].clone();
    sureal_continues_from_the_supervised_job(&server, &dir);
    pvn2_eval_flies_a_finished_job(&server, &training_report);
    crate::flights::live_flights_fly_the_trained_job(&server, &dir, "pvn2-toy");
    drop(server);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A `pvn2-sureal` job over HTTP: the toy preset (`examples/jobs/pvn2-sureal-toy.json`),
/// continuing from the finished `pvn2-toy` job (`start_from`: its flights and Stage 1, so
/// no Stage 1 training), runs SuReAL to `succeeded`; its events carry the RL metrics of
/// every iteration and the report SuReAL's summary, its rollout logs the reward channels,
/// and SuReAL's two networks download as checkpoints and load. A start that does not exist
/// or was trained on other data is refused naming `start_from`.
fn sureal_continues_from_the_supervised_job(server: &Server, dir: &std::path::Path) {
    let preset =
        std::fs::read_to_string(workspace_root().join("examples/jobs/pvn2-sureal-toy.json"))
            .unwrap();
    let mut spec: serde_json::Value = serde_json::from_str(&preset).unwrap();
    spec["job_id"] = "sureal-toy".into();
    // A config that asks for another method contradicts the kind.
    let mut bad = spec.clone();
    bad["config"]["method"] = "supervised".into();
    let r = server.request("POST", "/v1/jobs", Some(&bad.to_string()));
    assert_eq!(r.status, 422, "{}", String::from_utf8_lossy(&r.body));
    assert_eq!(r.json()["field"], "config.method");
    for (start, other_data, why) in [
        ("no-such-job", false, "no job"),
        ("pvn2-toy", true, "data.episodes"),
    ] {
        let mut bad = spec.clone();
        bad["start_from"] = start.into();
        if other_data {
            bad["config"]["data"]["episodes"] = 95.into();
        }
        let r = server.request("POST", "/v1/jobs", Some(&bad.to_string()));
        assert_eq!(r.status, 422, "{}", String::from_utf8_lossy(&r.body));
        let body = r.json();
        assert_eq!(body["field"], "start_from", "{body}");
        assert!(body["message"].as_str().unwrap().contains(why), "{body}");
    }
    spec["start_from"] = "pvn2-toy".into();
    let r = server.request("POST", "/v1/jobs", Some(&spec.to_string()));
    assert_eq!(r.status, 201, "{}", String::from_utf8_lossy(&r.body));

    let (status, events) = follow_sse(
        &server.addr,
        "/v1/jobs/sureal-toy/events",
        TOKEN,
        None,
        |_| false,
    );
    assert_eq!(status, 200);
    let states: Vec<&str> = events
        .iter()
        .filter(|e| e.data["type"] == "state")
        .filter_map(|e| e.data["state"].as_str())
        .collect();
    assert_eq!(states, ["queued", "running", "succeeded"], "{events:?}");
    let stages: Vec<&str> = events
        .iter()
        .filter(|e| e.data["type"] == "stage")
        .filter_map(|e| e.data["stage"].as_str())
        .collect();
    assert!(
        !stages.contains(&"stage 1"),
        "Stage 1 was taken over: {stages:?}"
    );
    assert!(stages.contains(&"sureal"), "{stages:?}");
    assert!(
        events.iter().any(|e| e.data["type"] == "log"
            && e.data["line"]
                .as_str()
                .is_some_and(|l| l.contains("started from"))),
        "no start log line"
    );
    let series = |name: &str| -> Vec<f64> {
        events
            .iter()
            .filter(|e| e.data["type"] == "metric" && e.data["name"] == name)
            .filter_map(|e| e.data["value"].as_f64())
            .collect()
    };
    for name in [
        "rl/mean_return",
        "rl/success",
        "rl/policy_loss",
        "rl/value_loss",
        "rl/entropy",
        "rl/approx_kl",
        "rl/reward/stop",
        "rl/reward/step",
    ] {
        let v = series(name);
        assert_eq!(v.len(), 6, "{name}: one value per RL iteration, got {v:?}");
        assert!(v.iter().all(|x| x.is_finite()), "{name}: {v:?}");
    }
    // The greedy policy's held-out success every third iteration: the learning curve.
    let curve = series("rl/eval_success");
    assert_eq!(curve.len(), 2, "{curve:?}");
    assert!(curve.iter().all(|s| (0.0..=1.0).contains(s)), "{curve:?}");
    let result = events
        .iter()
        .find(|e| e.data["type"] == "result")
        .expect("a result event");
    assert_eq!(
        result.data["report"]["sureal"]["rl"]
            .as_array()
            .map(Vec::len),
        Some(6)
    );

    let (names, cks) = checkpoints(server, "sureal-toy");
    // After the four evaluation episodes come two rollouts with their rewards and values.
    let ep = server.request("GET", "/v1/jobs/sureal-toy/episodes/4", None);
    assert_eq!(ep.status, 200);
    let file = dir.join("rollout-4.mcap");
    std::fs::write(&file, &ep.body).unwrap();
    let log = aviary_server::episode_log::read_mcap(&file).unwrap();
    aviary_tests::episode_log::check_episode_log(&log, "arena-cage");
    let actions = log.channels["/actions"].messages;
    for topic in ["/rl/reward", "/rl/value"] {
        let c = &log.channels[topic];
        assert!(
            c.messages >= 1 && c.messages <= actions,
            "{topic}: {} messages for {actions} actions",
            c.messages
        );
    }
    let device = burn::tensor::Device::flex();
    for name in ["sureal-stage1", "sureal-control"] {
        assert!(names.iter().any(|n| n == name), "{names:?}");
        let local = dir.join("download").join(name);
        download_checkpoint(server, &cks, "sureal-toy", name, &local);
        if name == "sureal-control" {
            load_control(&local, &device).unwrap();
        } else {
            load_stage1(&local, &device).unwrap();
        }
    }
}

/// Runs an evaluation job to its end (it must succeed and stream `eval/success_rate`) and
/// returns its result report.
fn run_to_result(server: &Server, spec: &serde_json::Value) -> serde_json::Value {
    let events = server.run_job(spec);
    assert!(
        events
            .iter()
            .any(|e| e.data["type"] == "metric" && e.data["name"] == "eval/success_rate"),
        "no eval/success_rate metric"
    );
    result_report(&events)
}

/// `pvn2-eval` jobs over HTTP (the kind added through the registry): an instruction file
/// generated here is flown by the oracle and by the trained `pvn2-toy` student, each report
/// holding exactly the file's instructions; the student on the run's own held-out episodes
/// reproduces the training job's evaluation episode for episode; a missing or unfinished
/// start is refused naming `start_from`.
fn pvn2_eval_flies_a_finished_job(server: &Server, training: &serde_json::Value) {
    use aviary_proto::{EpisodeSpec, PolicySpec, WorldKind, WorldSpec};
    use aviary_sim::episode::Task;
    use aviary_sim::instructions::{InstructionRecord, InstructionSet};
    let mut set = InstructionSet::default();
    for seed in 9_000..9_004 {
        let spec = EpisodeSpec::new(
            WorldSpec::preset(WorldKind::ArenaCage),
            seed,
            PolicySpec::Expert,
        );
        if let Task::Arena(t) = Task::from_spec(&spec).unwrap() {
            set.instructions.push(InstructionRecord::from_instruction(
                WorldKind::ArenaCage,
                &t.arena,
                &t.instruction,
            ));
        }
    }
    assert_eq!(set.instructions.len(), 4);
    let file: serde_json::Value = serde_json::from_str(&set.to_json()).unwrap();
    let texts: Vec<&str> = set.instructions.iter().map(|i| i.text.as_str()).collect();

    for bad in [
        serde_json::json!({"kind": "pvn2-eval"}),
        serde_json::json!({"kind": "pvn2-eval", "start_from": "no-such-job"}),
    ] {
        let r = server.request("POST", "/v1/jobs", Some(&bad.to_string()));
        assert_eq!(r.status, 422, "{}", String::from_utf8_lossy(&r.body));
        assert_eq!(r.json()["field"], "start_from");
    }

    let mut oracle_success = 0.0;
    for policy in ["oracle", "student"] {
        let spec = serde_json::json!({
            "kind": "pvn2-eval",
            "start_from": "pvn2-toy",
            "config": {"instructions": file, "policy": policy},
        });
        let report = run_to_result(server, &spec);
        let flown: Vec<&str> = report["results"]
            .as_array()
            .unwrap()
            .iter()
            .filter_map(|r| r["instruction"].as_str())
            .collect();
        assert_eq!(flown, texts, "{policy}: the file's instructions, in order");
        assert_eq!(report["episodes"], 4, "{policy}");
        let success = report["success_rate"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&success), "{policy}: {success}");
        if policy == "oracle" {
            oracle_success = success;
        }
    }
    // The carrot oracle follows the file's ground-truth paths (87.5% on held-out sets).
    assert!(oracle_success >= 0.5, "oracle success {oracle_success}");

    // The same networks on the run's own first held-out batch: the training job's numbers.
    let batch = 20;
    let spec = serde_json::json!({
        "kind": "pvn2-eval",
        "start_from": "pvn2-toy",
        "config": {"episodes": batch},
    });
    let report = run_to_result(server, &spec);
    let outcomes = |r: &serde_json::Value| -> Vec<serde_json::Value> {
        r["results"].as_array().unwrap()[..batch]
            .iter()
            .map(|e| serde_json::json!([e["seed"], e["outcome"], e["metrics"]]))
            .collect()
    };
    assert_eq!(outcomes(&report), outcomes(&training["eval"]));
}
