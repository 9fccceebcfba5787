//! `aviary train orchard` killed with SIGKILL resumes from its last checkpoint when rerun on
//! the same directory, without redoing finished stages; bad configs exit with code 2.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const TINY: &str = r#"{
  "teacher": {"episodes": 16, "batch": 16},
  "segmenter": {"steps": 40},
  "student": {"steps": 600, "checkpoint_every": 100},
  "dagger": {"learner_steps": 0},
  "eval": {"head_on": 2, "hidden": 1, "no_fruit": 1, "per_occlusion_bin": 0, "batch": 4}
}"#;

fn student_steps(out: &Path) -> Vec<u64> {
    let mut v: Vec<u64> = std::fs::read_dir(out.join("student"))
        .map(|d| {
            d.flatten()
                .filter(|e| e.path().join("config.json").exists())
                .filter_map(|e| e.file_name().to_str()?.strip_prefix("step-")?.parse().ok())
                .collect()
        })
        .unwrap_or_default();
    v.sort_unstable();
    v
}

fn shards(out: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(out.join("dataset/dataset.json")).unwrap();
    serde_json::from_str::<serde_json::Value>(&text).unwrap()["shards"].clone()
}

#[test]
fn a_killed_training_run_resumes_from_its_last_checkpoint() {
    let root = std::env::temp_dir().join(format!("aviary-train-resume-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    let cfg = root.join("tiny.json");
    std::fs::write(&cfg, TINY).unwrap();
    let out = root.join("run");
    let args = [
        "train",
        "orchard",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    let mut child = Command::new(env!("CARGO_BIN_EXE_aviary"))
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while student_steps(&out).is_empty() {
        assert!(
            t0.elapsed() < Duration::from_secs(300),
            "no checkpoint appeared"
        );
        assert!(
            child.try_wait().unwrap().is_none(),
            "training ended before a checkpoint"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let before = student_steps(&out);
    let last = *before.last().unwrap();
    assert!(last < 600, "the run finished before it was killed");
    let teacher = shards(&out);

    let rerun = Command::new(env!("CARGO_BIN_EXE_aviary"))
        .args(args)
        .args(["--json"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&rerun.stderr);
    assert!(rerun.status.success(), "rerun failed: {stderr}");
    assert!(
        stderr.contains(&format!("resuming the student at step {last}")),
        "did not resume from step {last}: {stderr}"
    );
    assert_eq!(shards(&out), teacher, "the teacher data was rewritten");
    assert!(
        !stderr.contains("stage=\"segmenter\""),
        "the segmenter was retrained"
    );
    let report: serde_json::Value = serde_json::from_slice(&rerun.stdout).unwrap();
    assert_eq!(report["steps"], 600);
    assert_eq!(report["eval"]["head_on"]["episodes"], 2);

    // The finished run's directory refuses another configuration, naming the problem.
    std::fs::write(&cfg, r#"{"seed": 9}"#).unwrap();
    let other = Command::new(env!("CARGO_BIN_EXE_aviary"))
        .args(args)
        .output()
        .unwrap();
    assert_eq!(other.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&other.stderr).contains("another configuration"));
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn a_bad_orchard_config_exits_with_code_2_naming_the_field() {
    let root = std::env::temp_dir().join(format!("aviary-train-bad-{}", std::process::id()));
    std::fs::create_dir_all(&root).unwrap();
    let cfg = root.join("bad.json");
    std::fs::write(&cfg, r#"{"student": {"batch": 0}}"#).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_aviary"))
        .args([
            "train",
            "orchard",
            "--config",
            cfg.to_str().unwrap(),
            "--out",
        ])
        .arg(root.join("run"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("student.batch"), "{stderr}");
    assert!(
        !root.join("run").exists(),
        "a rejected config created the run directory"
    );
    let _ = std::fs::remove_dir_all(&root);
}
