"""Seconds per label of the receding-horizon expert, and how its episodes compare with the
full-horizon expert's, on the scenarios of a demonstrations config.

    python bench/bench_expert_labels.py                                  # configs/demos_tiny.yaml, N = 8
    python bench/bench_expert_labels.py --horizon-s 60 --windows 5:1,10:5 --json bench/results/expert_labels.json

For every scenario of the config (its mission cut to ``--horizon-s``): the full-horizon expert once,
then the receding-horizon expert for each ``--windows`` entry ``H:k`` (plan H steps, take k), each
with the config's planner settings. Prints a Markdown table: labels, seconds per label (median,
mean, max), MILP solves, the expert's status, J under ITM and ITM chain steps of the flown episode,
and the machine. A quick measurement, not the issue's throughput benchmark.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench._machine import cpu_model  # noqa: E402


def _row(name: str, window: str, ro, world) -> dict:
    from envs.mission.evaluate import score

    s = score(world, ro.positions_m, ro.velocities_mps, r_con_m=ro.r_con_m)
    secs = [r.seconds for r in ro.labels]
    return {
        "scenario": name, "expert": window, "labels": len(secs),
        "s_per_label_median": statistics.median(secs), "s_per_label_mean": statistics.fmean(secs),
        "s_per_label_max": max(secs), "episode_s": ro.seconds, "solves": ro.status.iterations,
        "status": ro.status.status, "time_limit_hit": ro.status.time_limit_hit,
        "J_itm": s.J_itm, "chain_steps_itm": s.steps_chain_up_itm, "n_steps": world.scenario.n_steps,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default=str(ROOT / "configs" / "demos_tiny.yaml"))
    ap.add_argument("--horizon-s", type=float, default=24.0, help="mission length, s (default 24: N = 8)")
    ap.add_argument("--windows", default="2:1,4:1,4:2", help="receding windows H:k, comma-separated")
    ap.add_argument("--json", default=None, help="also write the rows as JSON")
    args = ap.parse_args(argv)

    from agents.demos_config import build_scenario, deep_merge, load_demos_config
    from agents.experts import FullHorizonExpert, RecedingHorizonExpert, rollout
    from envs.mission.world import World

    cfg = load_demos_config(args.config)
    settings = cfg.expert.planner_settings(cfg.source_dir)
    cut = {"time": {"horizon_s": args.horizon_s}}
    rows = []
    for task in cfg.tasks():
        if task.source == "file":
            task = type(task)(**{**task.__dict__, "scenario": deep_merge(task.scenario, cut)})
        else:
            task = type(task)(**{**task.__dict__, "overrides": deep_merge(task.overrides, cut)})
        world = World(build_scenario(task))
        world.tin, world.link_model  # built once, outside the timings
        rows.append(_row(task.key, "full horizon", rollout(FullHorizonExpert(settings), world), world))
        for w in args.windows.split(","):
            h, k = (int(x) for x in w.split(":"))
            ex = RecedingHorizonExpert(settings, horizon_steps=h, execute_steps=k)
            rows.append(_row(task.key, f"receding H={h} k={k}", rollout(ex, world), world))
            print(f"{task.key} {w}: done", file=sys.stderr)

    print(f"machine: {os.cpu_count()} cores, {cpu_model()}, load {' '.join(f'{x:.2f}' for x in os.getloadavg())}, "
          f"{time.strftime('%Y-%m-%dT%H:%MZ', time.gmtime())}")
    print(f"config {Path(args.config).name}, missions cut to {args.horizon_s:g} s; planner: solver {settings.solver}, "
          f"{settings.time_limit_s:g} s and gap {settings.rel_gap:g} per solve, at most {settings.max_iterations} solves, "
          f"carry-over {settings.carry_over_s:g} s")
    print()
    print("| scenario | expert | N | labels | s/label median | mean | max | episode [s] | MILP solves | status | J ITM | ITM chain steps |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|")
    for r in rows:
        flag = " (time limit hit)" if r["time_limit_hit"] else ""
        print(f"| {r['scenario']} | {r['expert']} | {r['n_steps']} | {r['labels']} | {r['s_per_label_median']:.2f} "
              f"| {r['s_per_label_mean']:.2f} | {r['s_per_label_max']:.2f} | {r['episode_s']:.1f} | {r['solves']} "
              f"| {r['status']}{flag} | {r['J_itm']:.2f} | {r['chain_steps_itm']} |")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
