"""``skyrelay plan CONFIG --out DIR``: run the iterative MILP + ITM planner (Algorithm 3).

Loads the scenario and the planner settings (``--planner``, default ``configs/planner.yaml``; the
command-line overrides ``--solver``, ``--time-limit``, ``--max-iterations``, ``--rule`` win), runs
:func:`baselines.planner.plan` with a progress bar per iteration, prints a table of the iterations
and a summary of the plan, and writes into ``--out``:

- ``plan.json`` + ``plan.npz`` (:meth:`baselines.plan.Plan.save`, atomic),
- the figures of :func:`baselines.plots.write_figures` (Fig. 5, Fig. 6 (a)-(d), convergence),
- ``report.md``: the printed tables,
- ``manifest.json``, written last: the run's files with their sizes, its status (``complete`` or
  ``interrupted``), the termination and the scenario's fingerprint.

The run is one unit (:class:`envs.core.fileio.RunFolder`): it is written into a hidden staging
folder beside ``--out`` and renamed into place at the end, so ``--out`` holds the previous run or
this one, never a mix, and no temporary file survives any exit (a previous run there is replaced;
a folder holding other files is refused). ``--out`` is checked for writability before anything
is solved. The run holds a lock on ``--out`` (``.<name>.lock`` beside it) from start to end: a
second ``skyrelay plan`` into the same ``--out`` is refused at once (exit 2, naming the folder and
the first run's pid), and the staging folders a killed run left beside ``--out`` are removed by
the next run into it.

Signals. SIGINT (Ctrl-C) or SIGTERM while the planner runs stops it before its next MILP solve (a
solve in progress runs to its end, at most ``--time-limit``; SCIP ends its search at once on
Ctrl-C); the best plan so far is written, flagged ``interrupted``, without figures. A second
signal (counted as it arrives, also while a solve holds the process in native code, see
:mod:`agents.cli.signals`), or one before the planner started, stops without writing: ``--out``
is left as it was, whenever before the final rename the second signal comes. A signal while the
figures are drawn skips the figures and writes the rest, flagged; while the plan and the report
are saved it waits until the run is in place. An interrupted run never replaces a complete one:
when ``--out`` holds a run whose manifest says ``complete``, the interrupted run goes to the
folder beside it, ``<out>.interrupted`` (replacing an earlier interrupted run there).

Exit status: 0 with a plan (also a flagged, non-converged one: the flags are printed), 2 for a
user error (bad scenario or planner settings, an --out that cannot be written), 1 when the solver
produced no plan at all, 130 after SIGINT and 143 after SIGTERM (whatever was written).
"""

from __future__ import annotations

import argparse
import math
import re
import signal
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from agents.cli.signals import Interrupted, StopSignals
from envs.core.fileio import MANIFEST, RunFolder, check_output_folder, write_atomic

if TYPE_CHECKING:  # pragma: no cover
    from baselines.plan import IterationRecord, Plan
    from baselines.planner import PlannerSettings
    from envs.mission.world import World
    from envs.scenario.model import Scenario

__all__ = ["add_parser", "run_plan", "iteration_table", "summary_lines", "is_run_file", "time_limit_arg",
           "interrupted_target", "holds_complete_run", "INTERRUPTED_SUFFIX"]

INTERRUPTED_SUFFIX = ".interrupted"
"""Suffix of the sibling folder an interrupted run goes to when ``--out`` holds a complete run."""


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``plan`` subcommand to an ``argparse`` subparsers object."""
    pl = subparsers.add_parser("plan", help="run the iterative MILP + ITM planner (Algorithm 3)")
    pl.add_argument("config", help="scenario YAML, e.g. configs/paper.yaml")
    pl.add_argument("--out", required=True, help="output folder for the plan and figures")
    pl.add_argument("--planner", default=None, help="planner settings YAML (default configs/planner.yaml)")
    pl.add_argument("--solver", default=None, choices=["SCIP", "HIGHS", "CBC"], help="override the MILP solver")
    pl.add_argument("--time-limit", type=time_limit_arg, default=None, metavar="SECONDS",
                    help="override the per-solve time limit, s (a finite number > 0)")
    pl.add_argument("--max-iterations", type=int, default=None, help="override the iteration cap")
    pl.add_argument("--rule", default=None, choices=["fixed", "adaptive"], help="radius update rule")
    # argparse reads "-inf" (unlike "-5") as an option, and would answer "expected one argument":
    # take every negative number, -inf / -nan included, as a value, so that time_limit_arg judges it
    pl._negative_number_matcher = re.compile(r"^-(\d+\.?\d*([eE][-+]?\d+)?|\.\d+([eE][-+]?\d+)?|inf|infinity|nan)$",
                                             re.IGNORECASE)
    pl.set_defaults(func=run_plan)
    return pl


def time_limit_arg(text: str) -> float:
    """``--time-limit``: a finite number of seconds > 0. Parsed here (not by ``float``) so that
    ``-inf``, ``-5``, ``inf`` and ``nan`` reach this check and get its message (argparse would
    take ``-inf`` for an option), and a user error exits 2 in one line."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be a finite number of seconds > 0, got {text!r}")
    return value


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


def iteration_table(records: "Sequence[IterationRecord]") -> list[str]:
    """The per-iteration table (Markdown) of a plan's history."""
    lines = [
        "| it | R min..max [m] | R cut after it: pairs (max dR m) x cuts | status | gap | time [s] (limit) "
        "| in the solver / outside [s] | model / warm starts (in HiGHS) / ITM [s] | incumbent first / returned [s] | start kept "
        "| J solver | J ITM | failing hops (chain) | chain steps claimed / ITM / verified | anchored claims (refuted) | warm start |",
        "|---:|---|---|---|---:|---:|---:|---:|---:|---|---:|---:|---|---|---|---|",
    ]
    for r in records:
        rr = r.r_con_m
        t = r.build_time_s + r.solve_time_s + r.itm_time_s
        inside = r.solver_own_s if r.solver_own_s is not None else r.solve_time_s
        j_sol = r.cost_solver.get("total") if r.cost_solver else r.objective
        kept = "-" if r.warm_start_accepted is None else ("yes" if r.warm_start_accepted else "no")
        lines.append(
            f"| {r.index} | {rr.min():.0f}..{rr.max():.0f} | {r.n_r_changed} ({_fmt(r.r_shrink_max_m, '.0f')}) x {r.rule_steps} | {r.status} "
            f"| {_fmt(r.gap, '.2e')} | {t:.1f} ({_fmt(r.time_limit_s, 'g')}) | {inside:.1f} / {t - inside:.1f} "
            f"| {r.build_time_s - r.start_time_s:.1f} / {r.start_time_s:.1f} ({r.start_solver_s:.1f}) / {r.itm_time_s:.1f} "
            f"| {_fmt(r.first_incumbent_s, '.1f')} / {_fmt(r.incumbent_s, '.1f')} | {kept} | {_fmt(j_sol)} | {_fmt(r.j_itm)} "
            f"| {r.n_failing} ({r.n_failing_chain}) | {r.claimed_chain_steps} / {r.itm_chain_steps} / {r.verified_chain_steps} "
            f"| {f'{r.anchored_claims} ({r.anchor_steps_refuted})' if r.anchor_steps_allowed else '-'} | {r.warm_start} |"
        )
    return lines


def _times_line(plan: "Plan") -> str:
    """Where the planner's wall time went: in the solver (its own solving time where it reports
    one) and outside it (model build, warm starts with the part of them in HiGHS, handing the model
    over, ITM, the rest)."""
    s = plan.solver
    total = float(plan.total_time_s)
    solve = float(s.get("solve_time_total_s", 0.0))
    own = s.get("solver_own_total_s")
    inside = float(own) if own is not None else solve
    build, starts = float(s.get("build_time_total_s", 0.0)), float(s.get("start_time_total_s", 0.0))
    itm = float(s.get("itm_time_total_s", 0.0))
    start_highs = float(s.get("start_solver_total_s", 0.0))
    handover = f", handing the model to the solver {solve - inside:.1f}" if own is not None else ""
    other = total - solve - build - itm
    share = 100.0 * (total - inside) / total if total > 0 else 0.0
    return (f"- times: total {total:.1f} s; in the solver {inside:.1f}, outside it {total - inside:.1f} ({share:.0f} %): "
            f"model build {build - starts:.1f}, warm starts {starts:.1f} (in HiGHS {start_highs:.1f}){handover}, ITM {itm:.1f}, "
            f"the rest {other:.1f}; "
            f"solver {s.get('solver')}, formulation {s.get('formulation')}, {s.get('n_binaries')} binaries")


def summary_lines(plan: "Plan") -> list[str]:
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
        _times_line(plan),
        f"- replay: plan positions integrated from the env-projected velocities; max change from the solver's "
        f"positions {plan.dynamics_residual_m:.2e} m",
    ]
    for f in plan.flags:
        lines.append(f"- FLAG: {f}")
    return lines


def _settings_lines(sc: "Scenario", settings: "PlannerSettings") -> list[str]:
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


def is_run_file(name: str) -> bool:
    """Whether a file name in an output folder belongs to a ``skyrelay plan`` run (its outputs, or
    a temporary file of one)."""
    from baselines.plan import PLAN_JSON, PLAN_NPZ
    from baselines.plots import FIGURE_FILES

    outputs = {PLAN_JSON, PLAN_NPZ, "report.md", MANIFEST, *FIGURE_FILES.values()}
    return name in outputs or (name.startswith(".") and name.endswith((".tmp", ".bak")))


def holds_complete_run(folder: Path) -> bool:
    """Whether ``folder`` holds a run whose manifest says ``status: complete``."""
    from envs.core.fileio import read_json

    try:
        manifest = read_json(folder / MANIFEST)
    except ValueError:
        return False
    return isinstance(manifest, dict) and manifest.get("status") == "complete"


def interrupted_target(out: Path) -> Path:
    """Where an interrupted run is put: ``out``, unless ``out`` holds a complete run, which an
    interrupted one never replaces; then the folder beside it, ``<out>.interrupted``."""
    return out.with_name(out.name + INTERRUPTED_SUFFIX) if holds_complete_run(out) else out


def _load_inputs(args: argparse.Namespace) -> "tuple[World, PlannerSettings]":
    from baselines.planner import load_planner_settings
    from envs.mission.world import World
    from envs.scenario.model import load_scenario

    settings = load_planner_settings(args.planner).with_overrides(
        solver=args.solver, time_limit_s=args.time_limit, max_iterations=args.max_iterations, rule=args.rule
    )
    world = World(load_scenario(args.config, check_terrain=False))
    world.tin  # a TIN that cannot be built is the scenario's problem: report it before solving
    return world, settings


def run_plan(args: argparse.Namespace) -> int:
    """The ``plan`` subcommand (see the module docstring). Returns the exit status; a user error
    (bad input, an unusable --out) is raised for :func:`agents.cli.main` to report."""
    out = Path(args.out)
    with StopSignals() as stop:
        try:
            check_output_folder(out, what="--out")
            world, settings = _load_inputs(args)
            with RunFolder(out, is_run_file, what="--out") as run:
                return _plan_into(run, world, settings, stop)
        except Interrupted as exc:
            stop.signum = exc.signum
        except KeyboardInterrupt:  # SCIP stopped on Ctrl-C before any plan existed
            pass
    name = signal.Signals(stop.exit_code - 128).name
    print(f"skyrelay: {name}: stopped; nothing written ({out} is as it was)", file=sys.stderr)
    return stop.exit_code


def _plan_into(run: RunFolder, world: "World", settings: "PlannerSettings", stop: StopSignals) -> int:
    """Plan, write the run into ``run``'s staging folder and commit it; the exit status."""
    sc = world.scenario
    for line in _settings_lines(sc, settings):
        print(line)
    sys.stdout.flush()
    t0 = time.perf_counter()
    result = _run_planner(world, settings, stop)
    if result is None:
        return 1
    with stop.in_mode("hold"):  # from here the plan exists: a signal no longer discards it
        if result.termination == "interrupted" and stop.signum is None:
            stop.signum = int(signal.SIGINT)  # SCIP took the Ctrl-C itself
        return _write_run(run, result, world, settings, stop, wall_s=time.perf_counter() - t0)


def _run_planner(world: "World", settings: "PlannerSettings", stop: StopSignals) -> "Plan | None":
    """:func:`baselines.planner.plan` with a progress bar, stopping softly on a signal; None (after
    saying why) when the solver produced no plan."""
    from tqdm import tqdm

    from baselines.planner import NoPlanError, plan

    err = sys.stderr
    bar = tqdm(total=settings.max_iterations, desc="Algorithm 3", unit="it", file=err, leave=True, dynamic_ncols=True)

    def on_start(k: int, R: np.ndarray, limit_s: float) -> None:
        bar.set_description(f"it {k}: solving (R {R.min():.0f}..{R.max():.0f} m, limit {limit_s:g} s)")

    def on_iteration(rec: "IterationRecord") -> None:
        bar.update(1)
        bar.set_description(f"it {rec.index}: {rec.status}")
        bar.set_postfix(
            J=_fmt(rec.cost_solver.get("total") if rec.cost_solver else None, ".1f"),
            J_itm=_fmt(rec.j_itm, ".1f"),
            gap=_fmt(rec.gap, ".1e"),
            failing=rec.n_failing_chain,
            refresh=True,
        )

    try:
        with stop.in_mode("soft"):
            return plan(world, settings, on_solve_start=on_start, on_iteration=on_iteration,
                        should_stop=lambda: stop.signum is not None)
    except NoPlanError as exc:
        bar.close()
        if exc.diagnosis is not None:  # infeasible: say why in one line, and that nothing was written
            print(f"skyrelay: no plan, nothing written: {exc.diagnosis.summary()}", file=err)
            return None
        print(f"skyrelay: the solver produced no plan: {exc}", file=err)
        if exc.history:
            print("\n".join(iteration_table(exc.history)), file=err)
        print("nothing written; try a longer --time-limit or the constructive warm start (warm_start: true)", file=err)
        return None
    finally:
        bar.close()


def _write_run(run: RunFolder, result: "Plan", world: "World", settings: "PlannerSettings", stop: StopSignals,
               *, wall_s: float) -> int:
    """Print the tables, write plan, figures (unless a signal came), report and manifest, and put the
    run in place; called in ``hold`` mode. Returns the exit status."""
    sc = world.scenario
    from baselines.plots import FIGURE_FILES, write_figures

    staging = run.staging
    assert staging is not None
    stop.check_second()
    table = iteration_table(result.history)
    summ = summary_lines(result)
    print()
    print("\n".join(table))
    print()
    print("\n".join(summ))
    result.save(staging)
    figs: dict[str, Path] = {}
    if stop.signum is None:
        try:
            with stop.in_mode("raise"):
                figs = write_figures(result, world, staging)
        except Interrupted:
            figs = {}
            for name in FIGURE_FILES.values():
                (staging / name).unlink(missing_ok=True)
    signame = None if stop.signum is None else signal.Signals(stop.signum).name
    notes = [] if signame is None else [f"figures not drawn: the run was interrupted ({signame})"]
    report = "\n".join(
        [f"# skyrelay plan: {sc.name}", "", *(f"    {x}" for x in _settings_lines(sc, settings)), "", "## Iterations", "",
         *table, "", "## Plan", "", *summ, *(f"- {n}" for n in notes), "",
         f"wall time of the command's planning: {wall_s:.1f} s", ""]
    )
    _write_text(staging / "report.md", report)
    first = run.target
    if signame is not None:
        run.retarget(interrupted_target(first))
    out = run.commit({"format": "skyrelay-run", "status": "complete" if signame is None else "interrupted",
                      "termination": result.termination, "scenario": sc.name,
                      "scenario_fingerprint": result.scenario_fingerprint,
                      "figures": sorted(p.name for p in figs.values())},
                     before_rename=stop.check_second)
    print()
    print(f"plan: {out / 'plan.json'} + {out / 'plan.npz'}")
    if figs:
        print(f"figures: {', '.join(str(out / p.name) for p in figs.values())}")
    print(f"report: {out / 'report.md'}")
    if signame is None:
        return 0
    what = "best plan so far" if result.termination == "interrupted" else "plan"
    kept = "" if out == first else f"; {first} keeps its complete run"
    print(f"skyrelay: {signame}: interrupted; {out} holds the {what}, flagged in {MANIFEST} (no figures){kept}",
          file=sys.stderr)
    return stop.exit_code
