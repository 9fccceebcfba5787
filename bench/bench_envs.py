#!/usr/bin/env python3
"""Vector-environment throughput from Python against the same loop in Rust.

Alternates `aviary bench envs --json` (the Rust loop) with the same loop through the Python
package's Gymnasium environments, for several rounds, and prints each (world, num_envs)
median of env steps/s and the Python / Rust ratio: the binding's overhead.

    cargo build --release && maturin develop --release -m python/Cargo.toml   # or pip install ./python
    python bench/bench_envs.py --aviary target/release/aviary --rounds 3 --json

The loop: one fixed action per world (bench_actions in sim/src/vector_env/bench.rs), default
camera (128x96 RGB), after one warm-up step; episodes end and autoreset as in training.
"""

import argparse
import json
import statistics
import subprocess
import sys
import time

import gymnasium as gym
import numpy as np

import aviary

IDS = {"arena-cage": "aviary/ArenaCage-v0", "arena-large": "aviary/ArenaLarge-v0",
       "orchard": "aviary/Orchard-v0"}
ACTIONS = {"arena-cage": [0.3, 0.05, 0.0], "arena-large": [0.3, 0.05, 0.0],
           "orchard": [0.02, 0.0, 0.0, 0.02]}


def python_loop(world, num_envs, seconds):
    envs = gym.make_vec(IDS[world], num_envs=num_envs, vectorization_mode="vector_entry_point")
    actions = np.tile(np.asarray(ACTIONS[world], np.float32), (num_envs, 1))
    envs.reset()
    envs.step(actions)
    t0, steps = time.perf_counter(), 0
    while time.perf_counter() - t0 < seconds:
        envs.step(actions)
        steps += 1
    per_s = steps / (time.perf_counter() - t0)
    envs.close()
    return per_s * num_envs


def rust_loop(aviary_bin, worlds, num_envs, seconds):
    out = subprocess.run(
        [aviary_bin, "bench", "envs", "--json", "--seconds", str(seconds),
         "--num-envs", ",".join(map(str, num_envs)), "--worlds", ",".join(worlds)],
        check=True, capture_output=True, text=True).stdout
    report = json.loads(out.strip().splitlines()[-1])
    return {(r["world"], r["num_envs"]): r["env_steps_per_s"] for r in report["rows"]}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--aviary", default="target/release/aviary", help="the aviary binary")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--num-envs", default="1,8,64")
    ap.add_argument("--worlds", default="arena-cage,orchard")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    a = ap.parse_args()
    num_envs = [int(n) for n in a.num_envs.split(",")]
    worlds = a.worlds.split(",")
    rust, py = {}, {}
    for r in range(a.rounds):
        for key, v in rust_loop(a.aviary, worlds, num_envs, a.seconds).items():
            rust.setdefault(key, []).append(v)
        for w in worlds:
            for n in num_envs:
                py.setdefault((w, n), []).append(python_loop(w, n, a.seconds))
        print(f"round {r + 1}/{a.rounds} done", file=sys.stderr)
    rows = []
    for key in sorted(rust):
        rm, pm = statistics.median(rust[key]), statistics.median(py[key])
        rows.append({"world": key[0], "num_envs": key[1], "rust_env_steps_per_s": rm,
                     "python_env_steps_per_s": pm, "python_over_rust": pm / rm,
                     "rounds": a.rounds})
    if a.json:
        print(json.dumps({"aviary_version": aviary.__version__, "rows": rows}))
    else:
        for r in rows:
            print(f"{r['world']:<12} num_envs {r['num_envs']:>4}  Rust {r['rust_env_steps_per_s']:>9.1}"
                  f"  Python {r['python_env_steps_per_s']:>9.1} env steps/s"
                  f"  ratio {r['python_over_rust']:.3f}")


if __name__ == "__main__":
    main()
