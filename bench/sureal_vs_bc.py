#!/usr/bin/env python3
"""SuReAL against PVN2-BC from one shared supervised start, on the same wall-clock budget.

1. The shared start: `aviary train pvn2` with the given config (PVN2-BC; the default run).
2. SuReAL: `aviary train pvn2 --start-from START` with `"method": "sureal"` for a number of
   RL iterations; its periodic greedy evaluations are the learning curve.
3. PVN2-BC given the same extra time: supervised training continued from the same start,
   in segments (each `--start-from` the previous one, each ending with Stage 2's behaviour
   cloning and the closed-loop evaluation), until it has used as much wall time as SuReAL's
   stage did. Each segment's evaluation is a point of BC's learning curve.

Every evaluation flies the same held-out generated instructions. Writes `results.json` and
`sureal-vs-bc.svg` into --out. Standard library only.

    python3 bench/sureal_vs_bc.py --aviary target/release/aviary --out /tmp/svb \
        --sureal-iterations 200 --bc-segments 4
"""

import argparse
import json
import os
import subprocess
import sys
import time


def run_pvn2(aviary, out, cfg, start=None, log=None):
    """Runs one `aviary train pvn2` and returns (report, wall seconds)."""
    os.makedirs(out, exist_ok=True)
    cfg_path = os.path.join(out + ".config.json")
    with open(cfg_path, "w") as f:
        json.dump(cfg, f, indent=2)
    cmd = [aviary, "train", "pvn2", "--config", cfg_path, "--out", out, "--json"]
    if start:
        cmd += ["--start-from", start]
    t0 = time.monotonic()
    with open(log or os.devnull, "a") as err:
        p = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=err, check=False)
    wall = time.monotonic() - t0
    if p.returncode != 0:
        sys.exit(f"{' '.join(cmd)} exited {p.returncode}; see {log}")
    return json.loads(p.stdout), wall


def finished_or_run(aviary, out, cfg, start=None, log=None):
    """The report of a run finished earlier in `out` (an earlier `--stop-after`; its own
    report carries its timings), or `run_pvn2`'s."""
    finished = os.path.join(out, "report.json")
    if os.path.exists(finished):
        with open(finished) as f:
            report = json.load(f)
        return report, report["seconds"]
    return run_pvn2(aviary, out, cfg, start, log)


def summary(report):
    """Success, EMD and SEMD of a report's student evaluation, all and by segments."""
    e = report["eval"]
    out = {
        "success": e["success_rate"],
        "emd_m": e["emd_m"],
        "semd": e["semd"],
        "episodes": e["episodes"],
    }
    for k, g in e.get("by_segments", {}).items():
        out[f"success_{k}_segment"] = g["success_rate"]
        out[f"emd_m_{k}_segment"] = g["emd_m"]
        out[f"semd_{k}_segment"] = g["semd"]
    return out


def first_n_success(report, n):
    """Success rate on the first `n` evaluation instructions (SuReAL's periodic set)."""
    rs = report["eval"]["results"][:n]
    return sum(1 for r in rs if r["metrics"]["success"]) / max(1, len(rs))


def svg(curves, path, title, x_label="minutes after the shared supervised start"):
    """A minimal line plot: curves = {name: (colour, [(x, success)])}, x along `x_label`."""
    w, h, m = 640, 400, 56
    xs = [x for _, pts in curves.values() for x, _ in pts] or [1.0]
    ys = [y for _, pts in curves.values() for _, y in pts] or [1.0]
    x_max = max(xs) * 1.05 or 1.0
    y_max = max(0.1, max(ys) * 1.15)

    def px(x):
        return m + (w - 2 * m) * x / x_max

    def py(y):
        return h - m - (h - 2 * m) * y / y_max

    parts = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" '
        f'font-family="sans-serif" font-size="12">',
        f'<rect width="{w}" height="{h}" fill="white"/>',
        f'<text x="{w / 2}" y="20" text-anchor="middle" font-size="14">{title}</text>',
        f'<line x1="{m}" y1="{h - m}" x2="{w - m}" y2="{h - m}" stroke="black"/>',
        f'<line x1="{m}" y1="{m}" x2="{m}" y2="{h - m}" stroke="black"/>',
        f'<text x="{w / 2}" y="{h - 16}" text-anchor="middle">{x_label}</text>',
        f'<text x="16" y="{h / 2}" text-anchor="middle" '
        f'transform="rotate(-90 16 {h / 2})">success on held-out instructions</text>',
    ]
    for i in range(6):
        y = y_max * i / 5
        parts.append(
            f'<text x="{m - 6}" y="{py(y) + 4}" text-anchor="end">{100 * y:.0f}%</text>'
        )
        parts.append(
            f'<line x1="{m}" y1="{py(y)}" x2="{w - m}" y2="{py(y)}" stroke="#ddd"/>'
        )
    for i in range(6):
        x = x_max * i / 5
        parts.append(
            f'<text x="{px(x)}" y="{h - m + 16}" text-anchor="middle">{x:.0f}</text>'
        )
    for k, (name, (colour, pts)) in enumerate(curves.items()):
        if not pts:
            continue
        d = " ".join(f"{px(x):.1f},{py(y):.1f}" for x, y in pts)
        parts.append(
            f'<polyline points="{d}" fill="none" stroke="{colour}" stroke-width="2"/>'
        )
        for x, y in pts:
            parts.append(
                f'<circle cx="{px(x):.1f}" cy="{py(y):.1f}" r="3" fill="{colour}"/>'
            )
        ly = m + 16 * k
        parts.append(
            f'<line x1="{w - m - 200}" y1="{ly}" x2="{w - m - 180}" y2="{ly}" '
            f'stroke="{colour}" stroke-width="2"/>'
        )
        parts.append(f'<text x="{w - m - 174}" y="{ly + 4}">{name}</text>')
    parts.append("</svg>")
    with open(path, "w") as f:
        f.write("\n".join(parts) + "\n")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--aviary", default="target/release/aviary")
    ap.add_argument("--out", required=True)
    ap.add_argument("--config", help="the shared start's config (JSON); default: {}")
    ap.add_argument("--sureal-iterations", type=int, default=200)
    ap.add_argument("--eval-every", type=int, default=25)
    ap.add_argument("--eval-episodes", type=int, default=50)
    ap.add_argument("--bc-segments", type=int, default=4)
    ap.add_argument(
        "--budget-s",
        type=float,
        help="BC's extra wall time (default: what SuReAL's stage took)",
    )
    ap.add_argument(
        "--bc-step-s",
        type=float,
        help="seconds per Stage 1 step for sizing BC's segments (default: the start's)",
    )
    ap.add_argument(
        "--stop-after",
        choices=["start", "sureal"],
        help="stop after this arm (a later run with the same --out goes on from it)",
    )
    ap.add_argument(
        "--bc-minutes-from-budget",
        action="store_true",
        help="place BC's points at their share of the budget instead of their wall time "
        "(for a BC arm run beside other work: its steps, so its results, are the same)",
    )
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    log = os.path.join(a.out, "train.log")
    base = {}
    if a.config:
        with open(a.config) as f:
            base = json.load(f)
    results = {"command": " ".join(sys.argv), "config": base}

    start_dir = os.path.join(a.out, "start")
    start, start_wall = finished_or_run(a.aviary, start_dir, base, log=log)
    results["start"] = {"wall_s": start_wall, "seconds": start["seconds"], **summary(start)}
    steps0 = start["stage1"]["steps"]
    print(f"start: {results['start']}", flush=True)
    if a.stop_after == "start":
        return

    # Evaluations of the arms fly the same instructions; the oracle and baseline were
    # flown once, by the start.
    arm = dict(base)
    arm["eval"] = {**base.get("eval", {}), "references": False}

    sureal_cfg = dict(arm)
    sureal_cfg["method"] = "sureal"
    sureal_cfg["sureal"] = {
        **base.get("sureal", {}),
        "rl_iterations": a.sureal_iterations,
        "eval_every": a.eval_every,
        "eval_episodes": a.eval_episodes,
    }
    sureal, sureal_wall = finished_or_run(
        a.aviary, os.path.join(a.out, "sureal"), sureal_cfg, start_dir, log
    )
    s = sureal["sureal"]
    budget = a.budget_s or s["seconds"]
    curve = []
    per_iteration = s["seconds"] / max(1, len(s["rl"]))
    for r in s["rl"]:
        if r.get("eval_success") is not None:
            curve.append(
                {
                    "iteration": r["iteration"],
                    "minutes": (r["iteration"] + 1) * per_iteration / 60,
                    "success": r["eval_success"],
                    "emd_m": r["eval_emd_m"],
                }
            )
    results["sureal"] = {
        "wall_s": sureal_wall,
        "stage_s": s["seconds"],
        "rl_iterations": len(s["rl"]),
        "supervised_steps": s["supervised_steps"],
        "visited_episodes": s["visited_episodes"],
        "cores": s["cores"],
        "curve": curve,
        "returns": [r["mean_return"] for r in s["rl"]],
        **summary(sureal),
    }
    print(f"sureal: {results['sureal']}", flush=True)
    if a.stop_after == "sureal":
        return

    # BC's step time from the start's Stage 1 (its stages other than Stage 1 take ~1 min),
    # unless given (when the start shared the machine).
    step_s = a.bc_step_s or max(0.05, (start["seconds"] - 60.0) / max(1, steps0))
    results["bc_step_s"] = step_s
    seg_steps = max(1, int(budget / a.bc_segments / step_s))
    start_n = first_n_success(start, a.eval_episodes)
    bc_curve = [{"minutes": 0.0, "success": start_n, "steps": steps0}]
    prev, used, steps = start_dir, 0.0, steps0
    for i in range(a.bc_segments):
        steps += seg_steps
        cfg = dict(arm)
        cfg["stage1_training"] = {**base.get("stage1_training", {}), "steps": steps}
        d = os.path.join(a.out, f"bc-{steps}")
        r, wall = run_pvn2(a.aviary, d, cfg, prev, log)
        used += wall
        # On a machine shared with other work the wall time says little; the budget's
        # share then places the point (each segment is sized to an equal share).
        at = budget * (i + 1) / a.bc_segments if a.bc_minutes_from_budget else used
        bc_curve.append(
            {
                "minutes": at / 60,
                "wall_s": wall,
                "success": first_n_success(r, a.eval_episodes),
                "success_all": r["eval"]["success_rate"],
                "steps": steps,
            }
        )
        print(f"bc segment {i}: {bc_curve[-1]}", flush=True)
        prev = d
    results["bc"] = {
        "wall_s": used,
        "budget_s": budget,
        "stage1_steps": steps,
        "curve": bc_curve,
        **summary(r),
    }
    with open(os.path.join(a.out, "results.json"), "w") as f:
        json.dump(results, f, indent=2)
    svg(
        {
            "SuReAL (greedy, first %d)" % a.eval_episodes: (
                "#d62728",
                [(0.0, start_n)]
                + [(c["minutes"], c["success"]) for c in curve],
            ),
            "PVN2-BC, Stage 1 continued (first %d)" % a.eval_episodes: (
                "#1f77b4",
                [(c["minutes"], c["success"]) for c in bc_curve],
            ),
        },
        os.path.join(a.out, "sureal-vs-bc.svg"),
        "SuReAL vs PVN2-BC after a shared supervised start (arena-cage)",
    )
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
