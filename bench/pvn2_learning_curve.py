#!/usr/bin/env python3
"""PVN2's learning curve: held-out closed-loop success against Stage 1 steps.

The run keeps its intermediate Stage 1 checkpoints when its config says so
(`"stage1_training": {"keep_every": 1000}`); any other folder of `step-NNNNNNNN` checkpoints
of the run (copies taken while it trained) works too. Each one is flown with the run's own
Stage 2 (trained on the oracle's maps, so it does not depend on Stage 1's step) through
`aviary eval pvn2 --json`, on the same held-out generated instructions as the run's own
evaluation. The run's final checkpoint is read from its report. Writes `curve.json` and
`pvn2-learning-curve.svg` into --out. Standard library only.

    python3 bench/pvn2_learning_curve.py --aviary target/release/aviary --run RUN \
        --out /tmp/curve --episodes 400
"""

import argparse
import json
import os
import shutil
import subprocess
import sys

from sureal_vs_bc import svg

# What a Stage 1 checkpoint needs beside it to be flown as a run (`aviary eval pvn2`).
RUN_FILES = ["config.json", "vocabulary.json", "baseline.json", "stage2"]


def step_of(name):
    """The step of a `step-NNNNNNNN` directory name, or None."""
    if not name.startswith("step-"):
        return None
    try:
        return int(name[len("step-") :])
    except ValueError:
        return None


def as_run(run, checkpoint, scratch):
    """A run directory at `scratch` whose only Stage 1 checkpoint is `checkpoint`."""
    shutil.rmtree(scratch, ignore_errors=True)
    os.makedirs(os.path.join(scratch, "stage1"))
    for name in RUN_FILES:
        os.symlink(os.path.abspath(os.path.join(run, name)), os.path.join(scratch, name))
    os.symlink(
        os.path.abspath(checkpoint),
        os.path.join(scratch, "stage1", os.path.basename(checkpoint)),
    )
    return scratch


def evaluate(aviary, run_dir, episodes, heading):
    """`aviary eval pvn2 --json` of the student of `run_dir`."""
    cmd = [
        aviary, "eval", "pvn2", "--checkpoint", run_dir, "--json",
        "--episodes", str(episodes), "--start-heading", heading,
    ]
    p = subprocess.run(cmd, stdout=subprocess.PIPE, check=False)
    if p.returncode != 0:
        sys.exit(f"{' '.join(cmd)} exited {p.returncode}")
    return json.loads(p.stdout)


def point(step, e):
    """One curve point from an evaluation report (`eval` of a run's report)."""
    seg = e.get("by_segments", {})
    return {
        "step": step,
        "success": e["success_rate"],
        "success_ci95": e.get("success_ci95"),
        "emd_m": e["emd_m"],
        "success_1_segment": seg.get("1", {}).get("success_rate"),
        "success_2_segment": seg.get("2", {}).get("success_rate"),
        "goal_not_visible": e.get("goal_not_visible", {}).get("success_rate"),
        "episodes": e["episodes"],
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--aviary", default="target/release/aviary")
    ap.add_argument("--run", required=True, help="a finished `aviary train pvn2 --out` dir")
    ap.add_argument("--checkpoints", help="folder of step-* checkpoints (default: RUN/stage1)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--episodes", type=int, default=400)
    ap.add_argument("--start-heading", default="along-path")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    a.checkpoints = a.checkpoints or os.path.join(a.run, "stage1")
    with open(os.path.join(a.run, "report.json")) as f:
        report = json.load(f)
    final_step = report["stage1"]["steps"]
    # The run's own evaluation of its final checkpoint, on the task asked for.
    final = report["eval"]
    if final.get("start_heading") != a.start_heading:
        final = (report.get("random_heading") or {}).get("eval")
        if final is None or final.get("start_heading") != a.start_heading:
            sys.exit(f"{a.run}/report.json has no {a.start_heading} evaluation")
    steps = sorted(
        (s, os.path.join(a.checkpoints, n))
        for n in os.listdir(a.checkpoints)
        if (s := step_of(n)) is not None and s < final_step
    )
    curve = []
    for step, ck in steps:
        scratch = as_run(a.run, ck, os.path.join(a.out, "scratch"))
        e = evaluate(a.aviary, scratch, a.episodes, a.start_heading)
        curve.append(point(step, e))
        print(json.dumps(curve[-1]), flush=True)
    shutil.rmtree(os.path.join(a.out, "scratch"), ignore_errors=True)
    curve.append(point(final_step, final))
    out = {
        "run": os.path.abspath(a.run),
        "start_heading": a.start_heading,
        "train_episodes": report["train_episodes"],
        "curve": curve,
    }
    with open(os.path.join(a.out, "curve.json"), "w") as f:
        json.dump(out, f, indent=2)
    series = {
        "all": ("#1f77b4", [(p["step"], p["success"]) for p in curve]),
        "1 segment": ("#2ca02c", [(p["step"], p["success_1_segment"] or 0.0) for p in curve]),
        "2 segments": ("#d62728", [(p["step"], p["success_2_segment"] or 0.0) for p in curve]),
    }
    svg(
        series,
        os.path.join(a.out, "pvn2-learning-curve.svg"),
        f"PVN2 held-out success ({a.start_heading} start, {a.episodes} instructions)",
        x_label="Stage 1 steps (one oracle flight each)",
    )
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
