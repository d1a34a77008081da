"""Can the last solve of a plan do better? A neighbourhood search around a finished plan.

    python bench/bench_window_search.py runs/paper
    python bench/bench_window_search.py runs/paper --window 10 --stride 5 --limit 2 --sweeps 2 \\
        --nearest 1,5 --out bench/results/window_search

Takes a plan written by ``skyrelay plan`` and rebuilds the MILP of the solve that returned it
(its radii ``R_pqi`` less the planner's margin, its link floors, the scenario's planner settings).
Then, starting from the plan:

1. **The carry-over**: the connectivity binaries (``b~``, ``b_chain``) free, every motion binary
   fixed at the plan's (the planner's own neighbourhood, :func:`baselines.milp.solve.polish_start`).
2. **The window search**: the motion binaries (``b_vel``, ``b_obs``, ``b_col``, ``b_tin``) of the
   steps in a window freed as well, windows of ``--window`` steps every ``--stride`` steps,
   ``--limit`` seconds of HiGHS each, ``--sweeps`` passes; a better plan is kept and the search
   goes on from it. The result is flown and judged under ITM (J and verified chain-up steps).
3. ``--nearest HOP,STEP``: the smallest polyhedral length of directed hop ``HOP`` (0-based, in
   :func:`envs.core.chain.directed_hops` order) at plan step ``STEP`` (1-based) under all of the
   model's rows, solved by SCIP from the plan for ``--nearest-limit`` seconds, against the hop's
   radius there and its ITM margin along the plan: whether the chain can close at that step at all.

Plans whose solve used anchor boxes are refused (the boxes are not stored with the plan). Writes
``OUT.json`` and ``OUT.md`` with the command, commit, date and load.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench._machine import cpu_model  # noqa: E402
from bench.bench_planner_speed import _commit  # noqa: E402

DEFAULT_OUT = ROOT / "bench" / "results" / "window_search"


def motion_binaries(model: Any, lo: int, hi: int) -> list[Any]:
    """The motion binaries of plan steps ``lo+1 .. hi`` (rows ``lo .. hi-1`` of ``b_vel``, ``b_obs``,
    ``b_col``, ``b_tin``; ``b_vel`` row j is the velocity flown from step j)."""
    import pulp

    out = []
    for arr in (model.b_vel, model.b_obs, model.b_col, model.b_tin):
        a = np.asarray(arr, dtype=object)
        out += [v for v in a[max(lo, 0):min(hi, a.shape[0])].ravel() if isinstance(v, pulp.LpVariable)]
    return out


def rebuild(plan_dir: Path, scenario: str | None, planner: str | None) -> dict[str, Any]:
    """The plan, its world, the planner problem and the MILP of the solve that returned the plan."""
    from baselines.milp.model import build_model
    from baselines.plan import Plan
    from baselines.planner.loop import setup
    from baselines.planner.settings import load_planner_settings
    from envs.mission.world import World
    from envs.scenario.model import load_scenario

    plan = Plan.load(plan_dir)
    rec = plan.history[plan.selected_iteration]
    if getattr(rec, "anchor_steps_allowed", 0):
        raise SystemExit(f"{plan_dir}: the plan's solve used anchor boxes ({rec.anchor_steps_allowed} steps); "
                         "they are not stored with the plan, so its MILP cannot be rebuilt here")
    sc = load_scenario(scenario) if scenario else plan.scenario_object()
    world = World(sc)
    s = load_planner_settings(planner)
    problem, _ = setup(world, s, None, None, None, None)
    inst = problem.base.replace(r_con_m=np.maximum(np.asarray(rec.r_con_m) - s.radius_margin_m, 0.0),
                                link_floor_m=rec.link_floor_m if s.link_floors.enabled else None)
    t0 = time.perf_counter()
    model = build_model(inst, formulation=s.formulation, preprocess_comm=s.preprocess_comm,
                        preprocess_tin=s.preprocess_tin)
    return {"plan": plan, "record": rec, "problem": problem, "inst": inst, "model": model,
            "build_s": time.perf_counter() - t0}


def judge(ctx: dict[str, Any], values: dict[Any, float]) -> tuple[float, int, int]:
    """(J under ITM, chain-up steps under ITM, claimed and ITM-verified steps) of an assignment."""
    from baselines.planner.starts import trajectory_of
    from baselines.planner.verdict import flown
    from envs.mission.evaluate import score

    problem, model = ctx["problem"], ctx["model"]
    pos, vel = flown(problem, trajectory_of(model, values)[1])
    sc = score(problem.world, pos, vel, link_model=problem.link, r_con_m=np.asarray(ctx["record"].r_con_m),
               step_offset=problem.i0, v_prev_mps=ctx["inst"].v_prev_mps)
    chain = np.array([round(float(values[b])) if not isinstance(b, (int, float)) else b for b in model.b_chain])
    up = np.asarray(sc.chain_up_itm, dtype=bool)
    return float(sc.J_itm), int(up.sum()), int(np.sum(up & (chain > 0.5)))


def window_search(ctx: dict[str, Any], window: int, stride: int, limit_s: float, sweeps: int,
                  carry_over_s: float) -> dict[str, Any]:
    """The carry-over, then the window search (module docstring); every window's outcome."""
    import baselines.milp.solve as ms
    from tqdm import tqdm

    model, plan = ctx["model"], ctx["plan"]
    conn = model.connectivity_binaries()
    start = model.start_values(plan.positions_m, plan.velocities_mps)
    out: dict[str, Any] = {"start": {"J": model.objective_of(start), "violated_rows": len(model.start_violations(start))}}
    out["start"]["J_itm"], out["start"]["chain_up_itm"], out["start"]["verified"] = judge(ctx, start)
    t0 = time.perf_counter()
    res = ms.polish_start(model, start, time_limit_s=carry_over_s, free=conn)
    cur, j = (res[0], res[1]) if res is not None else (start, out["start"]["J"])
    out["carry_over"] = {"J": j, "seconds": time.perf_counter() - t0, "found": res is not None}
    n = model.instance.n_steps
    lows = list(range(0, max(n - window, 0) + 1, stride))
    if lows[-1] + window < n:
        lows.append(n - window)
    rows = []
    for sweep in range(sweeps):
        for lo in tqdm(lows, desc=f"window search, sweep {sweep + 1}/{sweeps}", leave=False):
            t = time.perf_counter()
            r = ms.polish_start(model, cur, time_limit_s=limit_s, free=conn + motion_binaries(model, lo, lo + window))
            dt = time.perf_counter() - t
            better = r is not None and r[1] < j - 1e-6 * max(1.0, abs(j))
            rows.append({"sweep": sweep + 1, "steps": [lo + 1, lo + window], "seconds": dt,
                         "J": r[1] if r is not None else None, "improved": bool(better)})
            if better:
                cur, j = r
    out["windows"] = rows
    out["end"] = {"J": j}
    out["end"]["J_itm"], out["end"]["chain_up_itm"], out["end"]["verified"] = judge(ctx, cur)
    return out


def nearest(ctx: dict[str, Any], hop: int, step: int, limit_s: float) -> dict[str, Any]:
    """The smallest polyhedral length of directed hop ``hop`` at plan step ``step`` under every row
    of the model (SCIP from the plan), with the radius and the plan's ITM margin there."""
    import pulp

    import baselines.milp.solve as ms
    from envs.core.chain import directed_hops

    model, plan, inst = ctx["model"], ctx["plan"], ctx["inst"]
    n_p, n = inst.n_uav, inst.n_steps
    hops = directed_hops(n_p)
    if not 0 <= hop < len(hops) or not 1 <= step <= n:
        raise SystemExit(f"--nearest {hop},{step}: hop must be 0..{len(hops) - 1} and step 1..{n}")
    p_node, q_node = hops[hop]

    def node(k: int, pos: Any) -> Any:
        if k == 0:
            return [float(x) for x in inst.base_m]
        if k == n_p + 1:
            return [float(x) for x in inst.target_m]
        return pos[step, k - 1]

    xi = np.asarray(model.con_directions, dtype=float)
    length = model.problem.add_variable("nearest_hop_length", 0, None, cat=pulp.LpContinuous)
    a, b = node(p_node, model.p), node(q_node, model.p)
    for k in range(xi.shape[0]):
        model.problem += (length >= pulp.lpSum(float(xi[k, j]) * (b[j] - a[j]) for j in range(3))), f"nearest_{k}"
    model.problem.setObjective(length + 0.0 * model.objective_one)
    start = model.start_values(plan.positions_m, plan.velocities_mps)
    pa, pb = node(p_node, plan.positions_m), node(q_node, plan.positions_m)
    start[length] = float(np.max(xi @ (np.asarray(pb, dtype=float) - np.asarray(pa, dtype=float))))
    sol = ms.solve(model, ms.SolverOptions(solver="SCIP", time_limit_s=limit_s, rel_gap=1e-4), warm_start=start)
    return {"hop": [int(p_node), int(q_node)], "step": step, "radius_m": float(ctx["record"].r_con_m[hop, step - 1]),
            "plan_length_m": start[length], "nearest_m": float(length.varValue) if length.varValue is not None else None,
            "bound_m": sol.bound, "status": sol.status, "seconds": float(sol.solve_time_s),
            "plan_margin_db": float(plan.margin_db[hop, step - 1])}


def markdown(result: dict[str, Any]) -> list[str]:
    ws = result["search"]
    lines = ["# A neighbourhood search around a finished plan", "",
             f"`{result['command']}`; {result['date']}; commit {result['commit']}; {result['machine']}; "
             f"load {result['load_before']}", "",
             f"Plan: `{result['plan']}` (iteration {result['iteration']} of its run); model built in "
             f"{result['build_s']:.1f} s.", "",
             "| plan | J (MILP) | J under ITM | chain up under ITM (verified) |", "|---|---:|---:|---:|",
             f"| as returned | {ws['start']['J']:.1f} | {ws['start']['J_itm']:.1f} | {ws['start']['chain_up_itm']} "
             f"({ws['start']['verified']}) |",
             f"| after the carry-over ({ws['carry_over']['seconds']:.1f} s) and the window search | {ws['end']['J']:.1f} | "
             f"{ws['end']['J_itm']:.1f} | {ws['end']['chain_up_itm']} ({ws['end']['verified']}) |", "",
             "| sweep | steps freed | HiGHS [s] | J found | better |", "|---:|---|---:|---:|---|"]
    for r in ws["windows"]:
        jf = "-" if r["J"] is None else f"{r['J']:.1f}"
        lines.append(f"| {r['sweep']} | {r['steps'][0]}-{r['steps'][1]} | {r['seconds']:.1f} | {jf} | "
                     f"{'yes' if r['improved'] else 'no'} |")
    nr = result.get("nearest")
    if nr:
        near = "none found" if nr["nearest_m"] is None else f"{nr['nearest_m']:.1f} m"
        bound = "-" if nr["bound_m"] is None else f"{nr['bound_m']:.1f} m"
        lines += ["", f"Nearest approach of hop {nr['hop'][0]}->{nr['hop'][1]} at step {nr['step']} under every row "
                  f"(SCIP, {nr['seconds']:.1f} s, {nr['status']}): {near} (bound {bound}); the plan's "
                  f"{nr['plan_length_m']:.1f} m, the radius {nr['radius_m']:.1f} m, the plan's ITM margin there "
                  f"{nr['plan_margin_db']:.2f} dB."]
    return lines + [""]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("plan", help="a folder written by `skyrelay plan` (plan.json + plan.npz)")
    ap.add_argument("--scenario", help="scenario YAML (default: the one stored with the plan)")
    ap.add_argument("--planner", help="planner settings YAML (default: the shipped defaults)")
    ap.add_argument("--window", type=int, default=10, help="steps freed per window (default 10)")
    ap.add_argument("--stride", type=int, default=5, help="steps between windows (default 5)")
    ap.add_argument("--limit", type=float, default=2.0, help="HiGHS seconds per window (default 2)")
    ap.add_argument("--sweeps", type=int, default=1, help="passes over the windows (default 1)")
    ap.add_argument("--carry-over", type=float, default=10.0, help="seconds of the carry-over (default 10)")
    ap.add_argument("--nearest", help="HOP,STEP: nearest approach of a directed hop at a plan step")
    ap.add_argument("--nearest-limit", type=float, default=60.0, help="SCIP seconds of --nearest (default 60)")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output stem: OUT.json and OUT.md")
    a = ap.parse_args(argv)
    if a.window < 1 or a.stride < 1 or a.limit <= 0 or a.sweeps < 1:
        ap.error("--window, --stride, --sweeps must be >= 1 and --limit > 0")
    near = None
    if a.nearest:
        try:
            near = tuple(int(x) for x in a.nearest.split(","))
            assert len(near) == 2
        except (ValueError, AssertionError):
            ap.error(f"--nearest {a.nearest!r}: give HOP,STEP, two integers")
    load = [round(x, 2) for x in os.getloadavg()]
    date = datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%MZ")
    ctx = rebuild(Path(a.plan), a.scenario, a.planner)
    result: dict[str, Any] = {
        "command": "python bench/bench_window_search.py " + " ".join(argv if argv is not None else sys.argv[1:]),
        "date": date, "commit": _commit(ROOT), "machine": f"{os.cpu_count()} cores, {cpu_model()}", "load_before": load,
        "plan": str(a.plan), "iteration": int(ctx["plan"].selected_iteration), "build_s": ctx["build_s"],
    }
    result["search"] = window_search(ctx, a.window, a.stride, a.limit, a.sweeps, a.carry_over)
    if near is not None:
        result["nearest"] = nearest(ctx, near[0], near[1], a.nearest_limit)
    result["load_after"] = [round(x, 2) for x in os.getloadavg()]
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.with_suffix(".json").write_text(json.dumps(result, indent=1, default=float) + "\n")
    text = "\n".join(markdown(result))
    a.out.with_suffix(".md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
