#!/usr/bin/env python3
"""Alternates `aviary bench train --json` and `bench/pytorch_peer.py --json` on one machine.

A measuring tool, not part of aviary or its tests. On a noisy shared machine one pair of runs
says little, so this runs both tools back to back for several rounds and reports each key's
median and the aviary / PyTorch ratio of the medians (and the per-round ratios' range).

    cargo build --release
    /tmp/torchenv/bin/python bench/compare_train.py --rounds 5 --seconds 3 [--device flex]

Needs PyTorch in the Python running it (see pytorch_peer.py for how to install it).
"""

import argparse
import json
import os
import statistics
import subprocess
import sys

KEYS = [
    "resnet8_64x64_batch32_samples_per_s",
    "resnet8_128x96_batch32_samples_per_s",
    "unet_64x64_batch16_samples_per_s",
    "resnet8_64x64_latency_batch1_ms",
    "resnet8_128x96_latency_batch1_ms",
    "unet_64x64_latency_batch1_ms",
    "lingunet_64x64_batch10_maps_per_s",
    "pvn2_stage1_frames_per_s",
    "lingunet_64x64_latency_batch1_ms",
    "pvn2_stage1_latency_batch1_ms",
]


def run_json(cmd):
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--device", default="flex", help="aviary's --device")
    ap.add_argument("--aviary", default="target/release/aviary")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    a = ap.parse_args()
    here = os.path.dirname(os.path.abspath(__file__))
    peer = [sys.executable, os.path.join(here, "pytorch_peer.py"), "--json", "--seconds", str(a.seconds)]
    ours_cmd = [a.aviary, "bench", "train", "--json", "--seconds", str(a.seconds), "--device", a.device]
    ours, theirs = [], []
    for r in range(a.rounds):
        # Alternate which goes first so slow drifts of the machine hit both alike.
        if r % 2 == 0:
            ours.append(run_json(ours_cmd))
            theirs.append(run_json(peer))
        else:
            theirs.append(run_json(peer))
            ours.append(run_json(ours_cmd))
        print(f"round {r + 1}/{a.rounds} done", file=sys.stderr)
    result = {
        "rounds": a.rounds,
        "aviary_backend": ours[0].get("backend"),
        "pytorch": theirs[0].get("torch"),
        "threads": ours[0].get("threads"),
        # Ratios count only beside the CPU and the kernels' path that gave them.
        "cpu": ours[0].get("cpu"),
        "aviary_kernels": ours[0].get("kernels"),
        "pytorch_cpu_capability": theirs[0].get("cpu_capability"),
    }
    rows = []
    for k in KEYS:
        if k not in ours[0] or k not in theirs[0]:
            continue
        mo = statistics.median(o[k] for o in ours)
        mt = statistics.median(t[k] for t in theirs)
        per_round = [o[k] / t[k] for o, t in zip(ours, theirs)]
        # Throughput: aviary / PyTorch (higher is better); latency: PyTorch / aviary (same sense).
        if k.endswith("_ms"):
            ratio = mt / mo
            per_round = [1.0 / x for x in per_round]
        else:
            ratio = mo / mt
        result[k] = {"aviary": mo, "pytorch": mt, "ratio": ratio, "ratio_min": min(per_round), "ratio_max": max(per_round)}
        rows.append((k, mo, mt, ratio, min(per_round), max(per_round)))
    if a.json:
        print(json.dumps(result))
    else:
        print(f"aviary backend {result['aviary_backend']} (kernels {result['aviary_kernels']}), torch {result['pytorch']} ({result['pytorch_cpu_capability']}), {a.rounds} rounds (medians)")
        print(f"CPU: {result['cpu']}")
        print("| measurement | aviary | PyTorch | ratio (speed-up of aviary) | per-round ratio |")
        print("| --- | --- | --- | --- | --- |")
        for k, mo, mt, ratio, lo, hi in rows:
            print(f"| {k} | {mo:.1f} | {mt:.1f} | {ratio:.2f} | {lo:.2f}-{hi:.2f} |")


if __name__ == "__main__":
    main()
