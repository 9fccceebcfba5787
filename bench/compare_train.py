#!/usr/bin/env python3
"""Alternates `aviary bench train --json` and `bench/pytorch_peer.py --json` on one machine.

A measuring tool, not part of aviary or its tests. On a noisy shared machine one pair of runs
says little, so this runs both tools back to back for several rounds and reports each key's
median and the aviary / PyTorch ratio of the medians (and the per-round ratios' range).

    cargo build --release
    /tmp/torchenv/bin/python bench/compare_train.py --rounds 5 --seconds 3 [--device flex]
        [--baseline OLD_BINARY]   # old-then-new: an older build in the same rotation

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
    ap.add_argument(
        "--baseline",
        help="an older aviary binary, run as a third tool in the same rotation; its medians "
        "and ratios to PyTorch are reported beside the new ones (old-then-new on one machine)",
    )
    a = ap.parse_args()
    here = os.path.dirname(os.path.abspath(__file__))
    peer = [sys.executable, os.path.join(here, "pytorch_peer.py"), "--json", "--seconds", str(a.seconds)]
    ours_cmd = [a.aviary, "bench", "train", "--json", "--seconds", str(a.seconds), "--device", a.device]
    base_cmd = [a.baseline] + ours_cmd[1:] if a.baseline else None
    ours, theirs, base = [], [], []
    tools = [(ours, ours_cmd), (theirs, peer)] + ([(base, base_cmd)] if base_cmd else [])
    for r in range(a.rounds):
        # Rotate which goes first so slow drifts of the machine hit every tool alike.
        k = r % len(tools)
        for results, cmd in tools[k:] + tools[:k]:
            results.append(run_json(cmd))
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
        base_ratio = None
        if base:
            mb = statistics.median(b[k] for b in base)
            base_ratio = mt / mb if k.endswith("_ms") else mb / mt
            result[k]["baseline"] = mb
            result[k]["baseline_ratio"] = base_ratio
        rows.append((k, mo, mt, ratio, min(per_round), max(per_round), base_ratio))
    if a.json:
        print(json.dumps(result))
    else:
        print(f"aviary backend {result['aviary_backend']} (kernels {result['aviary_kernels']}), torch {result['pytorch']} ({result['pytorch_cpu_capability']}), {a.rounds} rounds (medians)")
        print(f"CPU: {result['cpu']}")
        print("| measurement | aviary | PyTorch | ratio (speed-up of aviary) | per-round ratio | baseline's ratio |")
        print("| --- | --- | --- | --- | --- | --- |")
        for k, mo, mt, ratio, lo, hi, br in rows:
            b = f"{br:.2f}" if br is not None else "-"
            print(f"| {k} | {mo:.1f} | {mt:.1f} | {ratio:.2f} | {lo:.2f}-{hi:.2f} | {b} |")


if __name__ == "__main__":
    main()
