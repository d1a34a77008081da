"""``skyrelay plan CONFIG --out DIR``: run the iterative MILP + ITM planner (Algorithm 3).

Loads the scenario and the planner settings (``--planner``, default ``configs/planner.yaml``; the
command-line overrides ``--solver``, ``--time-limit``, ``--max-iterations``, ``--rule`` win), runs
:func:`baselines.planner.plan` with a progress bar per iteration, prints a table of the iterations
and a summary of the plan, and writes into ``--out``:

- ``plan.json`` + ``plan.npz`` (:meth:`baselines.plan.Plan.save`, atomic),
- the figures of :func:`baselines.plots.write_figures` (Fig. 5, Fig. 6 (a)-(d), convergence),
- ``report.md``: the printed tables.

Exit status: 0 with a plan (also a flagged, non-converged one: the flags are printed), 2 for a
user error (bad scenario or planner settings, an --out that is a file), 1 when the solver produced
no plan at all. Nothing is written before the plan exists, and every file is written to a
temporary name and renamed, so an interrupted run never leaves a half-written file.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from envs.core.fileio import write_atomic

__all__ = ["run_plan", "iteration_table", "summary_lines"]


def _fmt(x: Any, spec: str = ".2f", none: str = "-") -> str:
    if x is None:
        return none
    try:
        xf = float(x)
    except (TypeError, ValueError):
        return str(x)
    if math.isnan(xf):
        return none
    return format(xf, spec)


def iteration_table(plan: Any) -> list[str]:
    """The per-iteration table (Markdown)."""
    lines = [
        "| it | R min..max [m] | R cut after it: pairs (max dR m) x cuts | status | gap | time [s] (limit) | J solver | J ITM | failing hops (chain) | chain steps claimed / ITM / verified | warm start |",
        "|---:|---|---|---|---:|---:|---:|---:|---|---|---|",
    ]
    for r in plan.history if hasattr(plan, "history") else plan:
        rr = r.r_con_m
        t = r.build_time_s + r.solve_time_s + r.itm_time_s
        j_sol = r.cost_solver.get("total") if r.cost_solver else r.objective
        lines.append(
            f"| {r.index} | {rr.min():.0f}..{rr.max():.0f} | {r.n_r_changed} ({_fmt(r.r_shrink_max_m, '.0f')}) x {getattr(r, 'rule_steps', 1)} | {r.status} "
            f"| {_fmt(r.gap, '.2e')} | {t:.1f} ({_fmt(r.time_limit_s, 'g')}) | {_fmt(j_sol)} | {_fmt(r.j_itm)} "
            f"| {r.n_failing} ({r.n_failing_chain}) | {r.claimed_chain_steps} / {r.itm_chain_steps} / {r.verified_chain_steps} "
            f"| {r.warm_start} |"
        )
    return lines


def summary_lines(plan: Any) -> list[str]:
    """The final summary (Markdown)."""
    s = plan.solver
    vio = plan.score_itm.get("violation_counts", {})
    clear = plan.score_itm.get("min_clearance_m")
    lines = [
        f"- termination: **{plan.termination}**: {plan.message}",
        f"- returned plan: iteration {plan.selected_iteration} of {plan.n_iterations}; solver status {s.get('status')}, "
        f"gap {_fmt(s.get('gap'), '.2e')} (target {_fmt(s.get('rel_gap_target'), 'g')}, time limit {_fmt(s.get('time_limit_s'), 'g')} s per iteration)",
        "- J terms:",
        "",
        "  | | drag | acceleration | gravity | chain | total |",
        "  |---|---:|---:|---:|---:|---:|",
    ]
    for name, c in (("solver", plan.cost_solver), ("ITM", plan.cost_itm), ("proxy (R)", plan.cost_proxy)):
        lines.append(
            f"  | {name} | {_fmt(c.get('drag'))} | {_fmt(c.get('acceleration'))} | {_fmt(c.get('gravity'))} "
            f"| {_fmt(c.get('chain'))} | {_fmt(c.get('total'))} |"
        )
    lines += [
        "",
        f"- chain steps (of {plan.n_steps}): claimed by the MILP {plan.claimed_chain_steps}, up under ITM "
        f"{plan.itm_chain_steps}, claimed and ITM-verified {plan.verified_chain_steps}",
        f"- real-terrain clearance min: {_fmt(clear, '.1f')} m (d_TIN = {plan.scenario['safety']['d_tin_m']:g} m)",
        f"- violations (area, no-fly, collision, ground, crash): {', '.join(f'{k} {v}' for k, v in vio.items()) or '-'}",
        f"- times: total {plan.total_time_s:.1f} s (solve {s.get('solve_time_total_s', 0):.1f}, build "
        f"{s.get('build_time_total_s', 0):.1f}, ITM {s.get('itm_time_total_s', 0):.1f}); solver {s.get('solver')}, "
        f"formulation {s.get('formulation')}, {s.get('n_binaries')} binaries",
        f"- replay: plan positions integrated from the env-projected velocities; max change from the solver's "
        f"positions {plan.dynamics_residual_m:.2e} m",
    ]
    for f in plan.flags:
        lines.append(f"- FLAG: {f}")
    return lines


def _settings_lines(sc: Any, settings: Any) -> list[str]:
    r = settings.resolved(sc)
    return [
        f"scenario {sc.name}: {sc.n_uavs} UAVs, N = {sc.n_steps} steps of {sc.time.dt_s:g} s",
        f"planner: solver {r['solver']} ({r['formulation']}), time limit {r['time_limit_s']:g} s and gap "
        f"{r['rel_gap']:g} per iteration, at most {r['max_iterations']} iterations"
        + (f" / {r['total_time_limit_s']:g} s" if r["total_time_limit_s"] else ""),
        f"         radius rule {r['rule']}: R_init {r['r_con_init_m']:g} m, r_con {r['r_con_step_m']:g} m, min radius "
        f"{r['min_radius_m']:g} m; bound (46): {'off' if r['epsilon_chain'] is None else 'eps_chain = ' + str(r['epsilon_chain'])}; "
        f"warm start {'on' if r['warm_start'] else 'off'}; preprocessing comm {r['preprocess_comm']}, tin {r['preprocess_tin']}",
    ]


def _write_text(path: Path, text: str) -> None:
    write_atomic(path, lambda fh: fh.write(text.encode("utf-8")))


def run_plan(args: argparse.Namespace) -> int:
    """The ``plan`` subcommand (see the module docstring). Returns the exit status."""
    from baselines.planner import NoPlanError, PlannerConfigError, load_planner_settings, plan
    from envs.mission.world import World
    from envs.scenario.model import ScenarioError, load_scenario

    err = sys.stderr
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        print(f"skyrelay: error: --out {out} exists and is not a folder", file=err)
        return 2
    try:
        settings = load_planner_settings(getattr(args, "planner", None))
        settings = settings.with_overrides(
            solver=getattr(args, "solver", None),
            time_limit_s=getattr(args, "time_limit", None),
            max_iterations=getattr(args, "max_iterations", None),
            rule=getattr(args, "rule", None),
        )
        sc = load_scenario(args.config, check_terrain=False)
        world = World(sc)
        world.tin  # a TIN that cannot be built is the scenario's problem: report it before solving
    except (PlannerConfigError, ScenarioError, FileNotFoundError) as exc:
        print(f"skyrelay: error: {exc}", file=err)
        return 2

    for line in _settings_lines(sc, settings):
        print(line)
    sys.stdout.flush()

    from tqdm import tqdm

    bar = tqdm(total=settings.max_iterations, desc="Algorithm 3", unit="it", file=err, leave=True, dynamic_ncols=True)

    def on_start(k: int, R: np.ndarray) -> None:
        bar.set_description(f"it {k}: solving (R {R.min():.0f}..{R.max():.0f} m, limit {settings.time_limit_s:g} s)")

    def on_iteration(rec: Any) -> None:
        bar.update(1)
        bar.set_description(f"it {rec.index}: {rec.status}")
        bar.set_postfix(
            J=_fmt(rec.cost_solver.get("total") if rec.cost_solver else None, ".1f"),
            J_itm=_fmt(rec.j_itm, ".1f"),
            gap=_fmt(rec.gap, ".1e"),
            failing=rec.n_failing_chain,
            refresh=True,
        )

    t0 = time.perf_counter()
    try:
        result = plan(world, settings, on_solve_start=on_start, on_iteration=on_iteration)
    except NoPlanError as exc:
        bar.close()
        print(f"skyrelay: the solver produced no plan: {exc}", file=err)
        if exc.history:
            print("\n".join(iteration_table(exc.history)), file=err)
        print("nothing written; try a longer --time-limit or the constructive warm start (warm_start: true)", file=err)
        return 1
    finally:
        bar.close()
    wall = time.perf_counter() - t0

    table = iteration_table(result)
    summ = summary_lines(result)
    print()
    print("\n".join(table))
    print()
    print("\n".join(summ))

    from baselines.plots import write_figures

    out.mkdir(parents=True, exist_ok=True)
    result.save(out)
    figs = write_figures(result, world, out)
    report = "\n".join(
        [f"# skyrelay plan: {sc.name}", "", *(f"    {x}" for x in _settings_lines(sc, settings)), "", "## Iterations", "",
         *table, "", "## Plan", "", *summ, "", f"wall time of the command's planning: {wall:.1f} s", ""]
    )
    _write_text(out / "report.md", report)
    print()
    print(f"plan: {out / 'plan.json'} + {out / 'plan.npz'}")
    print(f"figures: {', '.join(str(p) for p in figs.values())}")
    print(f"report: {out / 'report.md'}")
    return 0
