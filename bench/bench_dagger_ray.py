#!/usr/bin/env python3
"""Orchard DAgger rollout throughput: the local executor against Ray with 1 and 2 rollout actors.

Starts a loopback-only Ray head and an `aviary serve --ray-address` on it, then runs the same
small orchard-dagger job (a fixed number of learner steps) alternately on each executor for
several rounds, and reports per executor the median rollout samples/s over the DAgger stage:
states the teacher labelled in rounds that reached the learner, divided by the stage's wall
time (the `dagger` stage event to the `evaluation` one). Ray and the server are stopped on
every exit path.

    cargo build --release -p aviary-server -p aviary-python
    python bench/bench_dagger_ray.py --aviary target/release/aviary \\
        --extension target/release/lib_aviary.so --rounds 2 --json

Needs `ray[default]` (tests/python/requirements.txt) in the interpreter running it.
"""

import argparse
import json
import os
import re
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
ROUND = re.compile(r"dagger round \d+: weights v\d+, \d+/\d+ successes, (\d+) of (\d+) states")


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def spec(executor, actors, learner_steps, episodes_per_round):
    s = {
        "kind": "orchard-dagger",
        "seed": 5,
        "config": {
            "teacher": {"episodes": 16, "batch": 8},
            "segmenter": {"steps": 20},
            "student": {"steps": 40, "checkpoint_every": 1000},
            "dagger": {"learner_steps": learner_steps, "episodes_per_round": episodes_per_round,
                       "publish_every": 20},
            "eval": {"head_on": 1, "hidden": 1, "no_fruit": 0, "per_occlusion_bin": 0, "batch": 2},
        },
    }
    if executor == "ray":
        s["executor"] = "ray"
        s["ray"] = {"rollout_actors": actors, "actor_cpus": 1}
    return s


def measure(client, job_spec):
    job = client.submit(job_spec)
    events = list(client.events(job["id"]))
    done = client.wait(job["id"])
    if done["state"] != "succeeded":
        raise RuntimeError(f"{job['id']} {done['state']}: {done.get('error')}")
    start = next(e["time"] for e in events if e["type"] == "stage" and e["stage"] == "dagger")
    end = next(e["time"] for e in events if e["type"] == "stage" and e["stage"] == "evaluation")
    visited, rounds = 0, 0
    for e in events:
        if e["type"] == "log" and start <= e["time"] <= end:
            m = ROUND.search(e["line"])
            if m:
                visited += int(m.group(2))
                rounds += 1
    return {"samples_per_s": visited / (end - start), "rounds": rounds, "visited": visited,
            "dagger_s": end - start}


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--aviary", default=str(REPO / "target/release/aviary"))
    p.add_argument("--extension", default=str(REPO / "target/release/lib_aviary.so"))
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--learner-steps", type=int, default=400)
    p.add_argument("--episodes-per-round", type=int, default=4)
    p.add_argument("--json", action="store_true")
    a = p.parse_args()

    work = Path(tempfile.mkdtemp(prefix="aviary-bench-ray-"))
    site = work / "site"
    (site / "aviary").mkdir(parents=True)
    for f in (REPO / "python/python/aviary").glob("*.py"):
        shutil.copy(f, site / "aviary" / f.name)
    shutil.copy(a.extension, site / "aviary" / "_aviary.so")
    sys.path.insert(0, str(site))
    import aviary

    env = dict(os.environ, PYTHONPATH=str(site), RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER="0",
               RAY_USAGE_STATS_ENABLED="0", RAY_memory_monitor_refresh_ms="0")
    env["PATH"] = f"{Path(sys.executable).parent}:{env.get('PATH', '')}"
    dash = free_port()
    server = None
    try:
        subprocess.run(
            ["ray", "start", "--head", "--node-ip-address=127.0.0.1", f"--port={free_port()}",
             "--dashboard-host=127.0.0.1", f"--dashboard-port={dash}", "--include-dashboard=true",
             "--num-cpus=3", "--num-gpus=0", f"--object-store-memory={256 << 20}",
             "--disable-usage-stats", f"--temp-dir={work / 'ray'}"],
            env=env, check=True, stdout=subprocess.DEVNULL, timeout=120)
        server = subprocess.Popen(
            [a.aviary, "serve", "--addr", "127.0.0.1:0", "--data-dir", str(work / "data"),
             "--token", "bench", "--ray-address", f"http://127.0.0.1:{dash}",
             "--ray-python", sys.executable],
            env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        first = server.stdout.readline()
        url = first.strip().removeprefix("aviary: listening on ").rstrip("/")
        client = aviary.Client(url, "bench")
        time.sleep(3)  # the dashboard's Jobs API comes up after `ray start` returns
        arms = [("local", 0), ("ray", 1), ("ray", 2)]
        results = {f"{e}-{n}" if e == "ray" else e: [] for e, n in arms}
        for r in range(a.rounds):
            for e, n in arms:
                key = f"{e}-{n}" if e == "ray" else e
                m = measure(client, spec(e, n, a.learner_steps, a.episodes_per_round))
                results[key].append(m)
                print(f"round {r} {key}: {m['samples_per_s']:.1f} samples/s "
                      f"({m['rounds']} rounds, {m['dagger_s']:.1f} s)", file=sys.stderr)
        summary = {
            k: {"samples_per_s": statistics.median(x["samples_per_s"] for x in v),
                "rounds": [x["rounds"] for x in v], "dagger_s": [round(x["dagger_s"], 1) for x in v]}
            for k, v in results.items()
        }
        if a.json:
            print(json.dumps(summary))
        else:
            for k, v in summary.items():
                print(f"{k:8} {v['samples_per_s']:8.1f} samples/s  rounds {v['rounds']}")
    finally:
        if server is not None:
            server.terminate()
            try:
                server.wait(timeout=30)
            except subprocess.TimeoutExpired:
                server.kill()
        subprocess.run(["ray", "stop", "--force"], env=env, stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL, timeout=60)
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
