"""Benchmark of the iterative planner (Algorithm 3) on the paper scenario: fixed vs adaptive radius rule.

    python bench/bench_planner.py                       # paper scenario, configs/planner.yaml, three rows
    python bench/bench_planner.py --rules fixed:paper   # only the paper's loop as printed
    python bench/bench_planner.py --planner configs/planner_exact.yaml
    python bench/bench_planner.py --horizon 60 --rules adaptive     # a quicker, shorter run

Rows (``--rules``, default ``fixed:paper,fixed,adaptive``): ``fixed:paper`` is the paper's loop as
printed (one cut of r_con per solve: ``fast_forward`` and ``carry_over_s`` off), ``fixed`` and
``adaptive`` the two radius rules with the planner file's other settings. For every row: solves
(MILP iterations), radius cuts (iterations of the paper's loop they stand for), total wall time (and time in the solver), termination, final J (solver,
under ITM, under the proxy), the fraction of steps with an ITM-verified chain, peak memory
(``ru_maxrss`` of a fresh child process per rule, so the rules do not share a peak). Prints a
Markdown table with the machine (nproc, CPU model) and the settings; ``--json`` also writes the
numbers.

The planner is expensive (each MILP solve may run to its time limit), so run this once, on an
otherwise idle machine, and quote its output as it is.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import resource
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench._machine import cpu_model  # noqa: E402


def _run_one(config: str, planner: str | None, row: str, horizon: float | None, overrides: dict, queue) -> None:
    rule, _, variant = row.partition(":")
    try:
        from baselines.planner import load_planner_settings, plan, settings_from_dict
        from envs.scenario.model import load_scenario, scenario_from_dict

        sc = load_scenario(config)
        if horizon is not None:
            d = sc.to_dict()
            d["time"]["horizon_s"] = horizon
            sc = scenario_from_dict(d, source_dir=sc.source_dir)
        overrides = dict(overrides)
        no_budget = overrides.pop("_no_budget", False)
        settings = load_planner_settings(planner).with_overrides(rule=rule, **overrides)
        data = settings.model_dump()
        if no_budget:
            data["total_time_limit_s"] = None
        if variant == "paper":
            data.update(fast_forward=False, carry_over_s=0.0)
        elif variant:
            raise ValueError(f"unknown row variant {variant!r} (known: 'paper')")
        settings = settings_from_dict(data)
        t0 = time.perf_counter()
        p = plan(sc, settings)
        wall = time.perf_counter() - t0
        queue.put(
            {
                "rule": row,
                "n_steps": p.n_steps,
                "iterations": p.n_iterations,
                "radius_cuts": sum(r.rule_steps for r in p.history[:-1]) + 1,
                "carry_over_starts": sum("carried over" in r.warm_start for r in p.history),
                "termination": p.termination,
                "wall_s": wall,
                "solve_s": p.solver["solve_time_total_s"],
                "statuses": [r.status for r in p.history],
                "gaps": [r.gap for r in p.history],
                "j_solver": p.cost_solver.get("total"),
                "j_itm": p.j_itm,
                "j_proxy": p.j_proxy,
                "verified_chain_steps": p.verified_chain_steps,
                "itm_chain_steps": p.itm_chain_steps,
                "claimed_chain_steps": p.claimed_chain_steps,
                "verified_fraction": p.verified_chain_steps / p.n_steps,
                "itm_fraction": p.itm_chain_steps / p.n_steps,
                "selected_iteration": p.selected_iteration,
                "flags": p.flags,
                "maxrss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
                "settings": settings.resolved(sc),
            }
        )
    except Exception as exc:  # noqa: BLE001 - reported in the table
        queue.put({"rule": row, "error": " ".join(f"{type(exc).__name__}: {exc}".split()),
                   "maxrss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0})


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default=str(ROOT / "configs" / "paper.yaml"))
    ap.add_argument("--planner", default=str(ROOT / "configs" / "planner.yaml"))
    ap.add_argument("--rules", default="fixed:paper,fixed,adaptive",
                    help="rows: fixed, adaptive, fixed:paper (the paper's loop as printed)")
    ap.add_argument("--horizon", type=float, default=None, help="override the horizon (s) for a shorter run")
    ap.add_argument("--time-limit", type=float, default=None, help="per-solve time limit (default: the planner file's)")
    ap.add_argument("--max-iterations", type=int, default=40,
                    help="iteration cap (default 40, so that the fixed rule can converge)")
    ap.add_argument("--total-time-limit", type=float, default=0.0,
                    help="total time budget per rule, s (default 0 = none, so that the fixed rule can converge)")
    ap.add_argument("--json", default=None, help="also write the results to this JSON file")
    args = ap.parse_args(argv)

    ctx = mp.get_context("spawn")
    results = []
    for rule in [r.strip() for r in args.rules.split(",") if r.strip()]:
        q = ctx.Queue()
        overrides = {"time_limit_s": args.time_limit, "max_iterations": args.max_iterations}
        if args.total_time_limit and args.total_time_limit > 0:
            overrides["total_time_limit_s"] = args.total_time_limit
        else:
            overrides["_no_budget"] = True
        proc = ctx.Process(target=_run_one, args=(args.config, args.planner, rule, args.horizon, overrides, q))
        proc.start()
        res = q.get()
        proc.join()
        results.append(res)
        print(f"# {rule}: done", file=sys.stderr, flush=True)

    import pulp

    try:
        import pyscipopt

        scip = f"pyscipopt {pyscipopt.__version__}"
    except Exception:  # noqa: BLE001
        scip = "pyscipopt n/a"
    print(f"machine: {os.cpu_count()} CPUs (nproc), {cpu_model()}; Python {platform.python_version()}, "
          f"PuLP {pulp.__version__}, {scip}")
    print(f"scenario: {args.config}" + (f" (horizon overridden to {args.horizon:g} s)" if args.horizon else "")
          + f"; planner settings: {args.planner} (rule overridden per row)")
    ok = [r for r in results if "error" not in r]
    if ok:
        s = ok[0]["settings"]
        print(f"per-iteration limits: time {s['time_limit_s']:g} s, gap {s['rel_gap']:g}; max {s['max_iterations']} "
              f"iterations; total budget {s['total_time_limit_s']}; r_con {s['r_con_step_m']:g} m; solver {s['solver']} "
              f"({s['formulation']})")
    print()
    print("| rule | N | solves | radius cuts | termination | wall [s] | solver [s] | J solver | J ITM | J proxy "
          "| ITM-verified chain steps | chain up under ITM | peak RSS [MB] |")
    print("|---|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in results:
        if "error" in r:
            print(f"| {r['rule']} | | | | error: {r['error']} | | | | | | | | {r['maxrss_mb']:.0f} |")
            continue
        print(
            f"| {r['rule']} | {r['n_steps']} | {r['iterations']} | {r['radius_cuts']} | {r['termination']} | {r['wall_s']:.1f} "
            f"| {r['solve_s']:.1f} | {r['j_solver']:.2f} | {r['j_itm']:.2f} | {r['j_proxy']:.2f} "
            f"| {r['verified_chain_steps']} ({100 * r['verified_fraction']:.0f} %) "
            f"| {r['itm_chain_steps']} ({100 * r['itm_fraction']:.0f} %) | {r['maxrss_mb']:.0f} |"
        )
    for r in ok:
        gaps = ", ".join("-" if g is None else f"{g:.1e}" for g in r["gaps"])
        print(f"\n{r['rule']}: statuses {r['statuses']}; gaps {gaps}; {r['carry_over_starts']} solve(s) started from "
              f"the carried-over plan; flags {r['flags']}")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1, default=str))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
