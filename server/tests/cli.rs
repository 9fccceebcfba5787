//! The `aviary` command line as outside tools see it: JSON on stdout, exit code 2 for bad
//! input with the field named.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::process::Command;

fn aviary(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_aviary"))
        .args(args)
        .output()
        .expect("aviary runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn tmp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("aviary-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir.join(name)
}

#[test]
fn episode_prints_a_summary_and_writes_a_record() {
    for (world, extra) in [
        ("arena-cage", vec![]),
        ("orchard", vec!["--scenario", "hidden"]),
        ("arena-large", vec![]),
    ] {
        let out = tmp(&format!("{world}.json"));
        let mut args = vec![
            "episode",
            "--world",
            world,
            "--seed",
            "4",
            "--policy",
            "expert",
            "--out",
            out.to_str().unwrap_or(""),
        ];
        args.extend(extra);
        let (code, stdout, stderr) = aviary(&args);
        assert_eq!(code, 0, "{stderr}");
        let summary: serde_json::Value =
            serde_json::from_str(stdout.trim()).expect("one JSON object");
        for key in ["outcome", "success", "steps", "sim_time_s"] {
            assert!(summary.get(key).is_some(), "summary lacks {key}: {stdout}");
        }
        assert!(
            ["success", "crash", "timeout", "left-path", "missed"]
                .contains(&summary["outcome"].as_str().unwrap_or(""))
        );
        let record: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&out).expect("record written"))
                .expect("record is JSON");
        assert_eq!(record["summary"], summary);
        assert!(record["trajectory"].as_array().is_some_and(|t| t.len() > 5));
    }
}

#[test]
fn same_seed_gives_byte_identical_episode_files() {
    let (a, b) = (tmp("det-a.json"), tmp("det-b.json"));
    for p in [&a, &b] {
        let (code, _, err) = aviary(&[
            "episode",
            "--world",
            "orchard",
            "--scenario",
            "head-on",
            "--seed",
            "11",
            "--out",
            p.to_str().unwrap_or(""),
        ]);
        assert_eq!(code, 0, "{err}");
    }
    assert_eq!(std::fs::read(&a).expect("a"), std::fs::read(&b).expect("b"));
}

#[test]
fn kinds_lists_the_registry_and_submit_checks_a_spec_before_sending_it() {
    let (code, out, err) = aviary(&["kinds", "--json"]);
    assert_eq!(code, 0, "{err}");
    let listed: serde_json::Value = serde_json::from_str(&out).expect("JSON");
    let names: Vec<&str> = listed
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|k| k["kind"].as_str())
        .collect();
    let registry: Vec<&str> = aviary_server::jobs::kinds::KINDS
        .iter()
        .map(|k| k.name())
        .collect();
    assert_eq!(names, registry);
    let grounding = listed
        .as_array()
        .and_then(|a| a.iter().find(|k| k["kind"] == "grounding"));
    assert_eq!(
        grounding.map(|k| k["start_from"].clone()),
        Some("optional".into())
    );

    // Refused here, naming the field, before any server is asked (none listens on port 9).
    let spec = tmp("rollout-with-start.json");
    std::fs::write(&spec, r#"{"kind": "rollout", "start_from": "earlier"}"#).expect("write");
    let path = spec.to_str().unwrap_or("");
    let (code, _, err) = aviary(&["submit", path, "--server", "http://127.0.0.1:9"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("start_from"), "{err}");
}

#[test]
fn bad_input_exits_2_and_names_the_problem() {
    let (code, _, err) = aviary(&["episode", "--world", "moon", "--seed", "1"]);
    assert_eq!(code, 2);
    assert!(err.contains("moon"), "{err}");
    let (code, _, err) = aviary(&["episode", "--world", "arena-cage", "--scenario", "hidden"]);
    assert_eq!(code, 2);
    assert!(err.contains("--scenario"), "{err}");
    let (code, _, err) = aviary(&["episode", "--world", "arena-cage", "--physics-dt", "0.5"]);
    assert_eq!(code, 2);
    assert!(err.contains("physics_dt_s"), "{err}");

    let bad = tmp("bad-paths.json");
    std::fs::write(
        &bad,
        r#"{"world_size": 4.7, "episodes": [{"path": [], "gt": [[0, 0], [1, 1]]}]}"#,
    )
    .expect("write");
    let (code, _, err) = aviary(&["metrics", "--paths", bad.to_str().unwrap_or("")]);
    assert_eq!(code, 2);
    assert!(err.contains("episodes[0].path"), "{err}");
    std::fs::write(&bad, r#"{"world_size": -1, "episodes": []}"#).expect("write");
    let (code, _, err) = aviary(&["metrics", "--paths", bad.to_str().unwrap_or("")]);
    assert_eq!(code, 2);
    assert!(err.contains("world_size"), "{err}");
    std::fs::write(
        &bad,
        r#"{"world_size": 4.7, "episodes": [{"path": [[0, 0]], "gt": "nope"}]}"#,
    )
    .expect("write");
    let (code, _, err) = aviary(&["metrics", "--paths", bad.to_str().unwrap_or("")]);
    assert_eq!(code, 2);
    assert!(err.contains("gt") || err.contains("invalid type"), "{err}");
    let (code, _, _) = aviary(&["metrics", "--paths", "/nonexistent/paths.json"]);
    assert_eq!(code, 2);
}

#[test]
fn metrics_prints_per_episode_values_and_every_aggregate() {
    let f = tmp("paths.json");
    std::fs::write(
        &f,
        r#"{"world_size": 4.7, "episodes": [
            {"path": [[0, 0], [2, 0]], "gt": [[0, 0], [2, 0]], "goal_visible": true},
            {"path": [[0, 0.3], [2, 0.3]], "gt": [[0, 0], [2, 0]], "goal_visible": false}]}"#,
    )
    .expect("write");
    let (code, stdout, err) = aviary(&["metrics", "--paths", f.to_str().unwrap_or("")]);
    assert_eq!(code, 0, "{err}");
    let r: serde_json::Value = serde_json::from_str(stdout.trim()).expect("json");
    let eps = r["episodes"].as_array().expect("episodes");
    assert_eq!(eps.len(), 2);
    for key in ["success", "stop_distance", "emd", "nemd", "semd"] {
        assert!(eps[0].get(key).is_some(), "{key}");
    }
    assert!((eps[1]["emd"].as_f64().unwrap_or(0.0) - 0.3).abs() < 1e-9);
    for group in ["all", "goal_visible", "goal_not_visible"] {
        for key in [
            "n",
            "success_rate",
            "mean_emd",
            "mean_nemd",
            "mean_semd",
            "mean_stop_distance",
            "median_stop_distance",
        ] {
            assert!(
                r["summary"][group].get(key).is_some(),
                "summary.{group}.{key}"
            );
        }
    }
}

#[test]
fn instructions_writes_a_loadable_set() {
    let f = tmp("set.json");
    let (code, _, err) = aviary(&[
        "instructions",
        "--world",
        "arena-cage",
        "--n",
        "5",
        "--seed",
        "3",
        "--out",
        f.to_str().unwrap_or(""),
    ]);
    assert_eq!(code, 0, "{err}");
    let set = aviary_sim::instructions::InstructionSet::load(&f).expect("loads");
    assert_eq!(set.instructions.len(), 5);
}

#[test]
fn render_writes_pngs_that_decode() {
    for (world, extra) in [
        ("arena-cage", vec![]),
        ("arena-large", vec![]),
        ("orchard", vec!["--scenario", "hidden"]),
    ] {
        let [rgb, ids, vis, depth, map] =
            ["rgb", "ids", "vis", "depth", "map"].map(|k| tmp(&format!("{world}-{k}.png")));
        let mut args = vec!["render", "--world", world, "--seed", "2"];
        args.extend(extra);
        let paths = [
            ("--out", &rgb),
            ("--mask", &ids),
            ("--mask-colour", &vis),
            ("--depth", &depth),
            ("--top-down", &map),
        ];
        let owned: Vec<String> = paths
            .iter()
            .flat_map(|(f, p)| [f.to_string(), p.to_string_lossy().into_owned()])
            .collect();
        args.extend(owned.iter().map(String::as_str));
        let (code, stdout, err) = aviary(&args);
        assert_eq!(code, 0, "{err}");
        let j: serde_json::Value = serde_json::from_str(stdout.trim()).expect("json");
        assert!(j["adapter"].as_str().is_some_and(|a| !a.is_empty()));
        let img = image::open(&rgb).expect("rgb decodes");
        assert_eq!((img.width(), img.height()), (128, 96));
        let m = image::open(&ids).expect("mask decodes").to_luma16();
        assert!(
            m.pixels().any(|p| p.0[0] > 1),
            "the mask shows objects beyond the ground"
        );
        assert!(
            image::open(&depth)
                .expect("depth decodes")
                .to_luma16()
                .pixels()
                .any(|p| p.0[0] > 0)
        );
        image::open(&vis).expect("colour mask decodes");
        image::open(&map).expect("map decodes");
    }
}

#[test]
fn ar_dataset_writes_an_index_and_images() {
    let dir = tmp("ar-set");
    let (code, stdout, err) = aviary(&[
        "ar-dataset",
        "--world",
        "arena-cage",
        "--n",
        "3",
        "--out",
        dir.to_str().unwrap_or(""),
    ]);
    assert_eq!(code, 0, "{err}");
    let j: serde_json::Value = serde_json::from_str(stdout.trim()).expect("json");
    assert_eq!(j["images"], 3);
    let index: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("index.json")).expect("index"))
            .expect("json");
    for s in index["samples"].as_array().expect("samples") {
        image::open(dir.join(s["image"].as_str().expect("image"))).expect("image decodes");
        image::open(dir.join(s["mask"].as_str().expect("mask"))).expect("mask decodes");
    }
    let (code, _, err) = aviary(&[
        "ar-dataset",
        "--world",
        "orchard",
        "--n",
        "3",
        "--out",
        dir.to_str().unwrap_or(""),
    ]);
    assert_eq!(code, 2);
    assert!(err.contains("--world"));
}
