"""The loop of Algorithm 3 (:func:`plan`, :func:`replan`): the run's setup, the iterations until a
termination, and the anchored phase after them (:mod:`baselines.anchors`)."""

from __future__ import annotations

import dataclasses
import inspect
import time
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

import baselines.milp.solve as milp_solve
from baselines.anchors import anchor_boxes
from baselines.plan import IterationRecord, Plan
from baselines.scenario_instance import StartState, instance_from_scenario, radius_window
from envs.core.chain import n_directed_hops
from envs.mission.world import World, as_world

from .iteration import (
    convergence,
    radius_floor,
    record,
    refute_anchors,
    solve_with_retry,
    update_floors,
    update_radii,
    verify,
)
from .fallback import flight_fallback
from .reach import link_reach_m, no_chain_reason
from .result import assemble, no_plan, select
from .settings import PlannerSettings
from .state import Callbacks, Problem, Run

if TYPE_CHECKING:  # pragma: no cover
    from envs.scenario.model import Scenario

__all__ = ["plan", "replan", "setup", "out_of_time"]


def plan(
    scenario: "World | Scenario",
    settings: PlannerSettings | None = None,
    *,
    start_state: Any = None,
    horizon_steps: int | None = None,
    r_con_m: Any = None,
    link_model: Any = None,
    on_solve_start: Callable[[int, np.ndarray], None] | None = None,
    on_iteration: Callable[[IterationRecord], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> Plan:
    """Run Algorithm 3 on a scenario and return the plan (see the module docstring).

    Args:
        scenario: the scenario, or its :class:`~envs.mission.world.World` (terrain, TIN, link model).
        settings: planner settings (default: the shipped ones, what ``skyrelay plan`` uses).
        start_state: None (the mission start) or ``(positions (n_p, 3), previous velocities
            (n_p, 3) or None, step i0)`` for a receding-horizon plan (see :func:`replan`).
        horizon_steps: steps to plan (default: to the mission's end).
        r_con_m: initial radii (scalar, per hop, the window or the whole mission ``(n_hops, N)``);
            default ``settings.r_con_init_m`` / the scenario's.
        link_model: the ITM link model (default: the world's).
        on_solve_start: called as ``f(iteration, R)`` before each solve (progress display), or as
            ``f(iteration, R, limit_s)`` with the solve's time limit when it takes three arguments.
        on_iteration: called with each :class:`IterationRecord` once its ITM check is done.
        should_stop: asked before each solve; True ends the loop with termination
            ``interrupted`` (as does a solve that SCIP stopped on Ctrl-C), returning the best plan so far.

    Raises:
        NoPlanError: the first solve gave no plan (status in the message).
        KeyboardInterrupt: interrupted before any plan existed.
        ValueError: a bad start state or radius array.
    """
    t_start = time.perf_counter()
    problem, radii = setup(scenario, settings, start_state, horizon_steps, r_con_m, link_model)
    run = new_run(problem, radii)
    t_check = time.perf_counter()
    reason = no_chain_reason(problem)
    run.check_s = time.perf_counter() - t_check
    if reason:
        # no chain can close: plan without one (radii 0: no hop can be claimed), in one solve
        run.radii = np.zeros_like(radii)
    calls = (on_solve_start, on_iteration, should_stop)
    boxes = None if reason else _first_anchors(problem)
    if boxes is not None:
        # the chain weight makes a held chain pay: anchored claims from the first solve on
        anchored = dataclasses.replace(problem, models={}, anchor_box_m=boxes)
        run.anchor_ok = np.ones(problem.n_steps, dtype=bool)
        run.radii = np.zeros_like(radii)  # claims inside the anchor boxes only: where ITM closed the chain
        _loop(anchored, run, reason, t_start, 0, calls)
        run.message += f" (anchored on the {problem.flight.label}'s flight from the first solve)"
    else:
        _loop(problem, run, reason, t_start, 0, calls)
    if not any(v is not None for v in run.verdicts):
        raise no_plan(run, problem)
    sel = select(run)
    if not reason:
        if boxes is None:
            run, sel = _anchored_phase(problem, run, sel, radii, t_start, calls)
        run, sel = flight_fallback(problem, run, sel, radii)
    return assemble(problem, run, sel, time.perf_counter() - t_start)


def _first_anchors(problem: Problem) -> np.ndarray | None:
    """Anchor boxes for the first solve on, or None for the paper's order (the radius-only loop,
    then the anchored phase when it did not converge).

    Anchored claims come first when the scenario's chain weight makes a held chain pay
    (``gamma_chain >= 2 Delta``, :func:`envs.mission.relay_task.step_cost_spread`: the relay task's
    weight) and the relay heuristic's flight holds the chain under ITM without breaking a rule. A
    MILP then claims the chain only with every UAV in its anchor box (radii 0): the distance model's
    claims are guesses of where the chain closes that ITM refutes over and over on sampled terrain,
    while the boxes hold a configuration at which ITM verified it. The chain-up steps that ITM
    grants elsewhere (in transit) still count in J under ITM. Whole missions only."""
    from envs.mission.relay_task import step_cost_spread

    s = problem.settings
    whole_mission = problem.i0 == 0 and problem.n_steps == problem.world.scenario.n_steps
    if not s.anchors.enabled or not whole_mission:
        return None
    w = problem.world.arrays
    if w.gamma_chain < 2.0 * step_cost_spread(w) - 1e-9:
        return None
    f = problem.flight
    if f.violations > 0 or f.steps_chain_up_itm == 0:
        return None
    return anchor_boxes(f, s.anchors)


def new_run(problem: Problem, radii: np.ndarray) -> Run:
    return Run(radii=radii.copy(), known_good=np.full(radii.shape, -np.inf),
                floors=np.zeros((problem.base.n_uav, problem.n_steps)))


def _loop(problem: Problem, run: Run, reason: str, t_start: float, k0: int, calls: Callbacks) -> None:
    """Algorithm 3's loop from iteration ``k0`` (module docstring), into ``run``: until converged,
    a radius at the floor, the iteration cap or the time budget (both counted from the run's start
    ``t_start``, over every phase), a solver failure or an interrupt."""
    s = problem.settings
    on_solve_start, on_iteration, should_stop = calls
    for k in range(k0, s.max_iterations):
        if should_stop is not None and should_stop():
            run.stop("interrupted", f"interrupted after {k} iteration(s)")
            return
        over = out_of_time(s, k, time.perf_counter() - t_start)
        if over:
            run.stop("time_budget", over)
            return
        last = run.history[-1] if run.history else None
        limits = s.limits(last is None, None if last is None else last.n_failing_chain)
        if on_solve_start is not None:
            _solve_started(on_solve_start, k, run.radii, limits.time_limit_s)
        solved = solve_with_retry(problem, run.radii, run.floors, run.anchor_ok, run.last_solution(), limits)
        sol = solved.solution
        if sol.solver_status == "userinterrupt":  # SCIP caught a Ctrl-C itself and cut the solve short
            run.stop("interrupted", f"interrupted (Ctrl-C) during the solve of iteration {k}")
            return
        rec = record(k, run.radii, run.floors, solved, s)
        rec.anchor_steps_allowed = int(run.anchor_ok.sum()) if run.anchor_ok is not None else 0
        verdict = verify(problem, rec, sol, run.radii) if sol.has_solution else None
        refuted = refute_anchors(run, rec, sol) if verdict is not None else None
        run.add(rec, sol, verdict, s.adaptive.neighbour_steps)
        if verdict is None:
            _notify(on_iteration, rec)
            run.stop("solver_failure", f"iteration {k}: the solver returned {sol.status!r}" + (f" ({sol.message})" if sol.message else ""))
            return
        if rec.n_failing_chain == 0:
            _notify(on_iteration, rec)
            run.stop(*convergence(problem, rec, reason))
            return
        run.floors, radius_failing = update_floors(problem, run.floors, rec, verdict)
        r_new = update_radii(problem, run.radii, rec, radius_failing, verdict, run.known_good,
                              fast_forward=refuted is None or not refuted.any())
        _notify(on_iteration, rec)
        floor = radius_floor(problem, r_new, run.radii, rec, k)
        run.radii = r_new
        if floor:
            run.stop("radius_exhausted", floor)
            return
    last = run.history[-1] if run.history else None
    run.stop("iteration_cap", f"iteration cap of {s.max_iterations} reached; "
             f"{last.n_failing_chain if last else '?'} claimed hop(s) still fail ITM")


def _anchored_phase(problem: Problem, run: Run, sel: int, radii: np.ndarray, t_start: float,
                    calls: Callbacks) -> tuple[Run, int]:
    """The anchored phase (:mod:`baselines.anchors`; whole missions only): when the loop did not
    converge, the relay heuristic's flight (the better of the placement flight and the straight
    line) has the chain up under ITM, and the loop's plan holds no ITM-verified claim or has the chain
    up on fewer steps or a higher J under ITM than that flight, run the loop again with anchor
    boxes from that flight, within what is left of the iteration cap and the time budget, and return
    the better plan under ITM (no violation first, then the lower J under ITM; ties: the first
    phase's). Returns the run to assemble (both phases' records, numbered on) and its selected
    iteration."""
    s = problem.settings
    rec = run.history[sel]
    k0 = len(run.history)
    # the heuristic flies the whole mission: its boxes and flight mean nothing to a window
    whole_mission = problem.i0 == 0 and problem.n_steps == problem.world.scenario.n_steps
    if (not s.anchors.enabled or not whole_mission or run.termination == "interrupted"
            or k0 >= s.max_iterations or out_of_time(s, k0, time.perf_counter() - t_start)):
        return run, sel
    f = problem.flight
    if f.steps_chain_up_itm == 0 or f.violations > 0:
        return run, sel
    if run.termination == "converged" or (rec.verified_chain_steps > 0 and rec.itm_chain_steps >= f.steps_chain_up_itm
                                          and rec.j_itm is not None and rec.j_itm <= f.j_itm):
        return run, sel
    boxes = anchor_boxes(problem.flight, s.anchors)
    if boxes is None:
        return run, sel
    problem.models.clear()  # the first phase's MILP is done with: free it before the anchored one is built
    anchored = dataclasses.replace(problem, models={}, anchor_box_m=boxes)
    run2 = new_run(problem, radii)
    run2.anchor_ok = np.ones(problem.n_steps, dtype=bool)
    _loop(anchored, run2, "", t_start, k0, calls)
    good = [j for j, v in enumerate(run2.verdicts) if v is not None]
    if not good:
        run.message += f"; an anchored phase found no plan ({run2.termination}: {run2.message})"
        return run, sel
    sel2 = select(run2)
    v1, v2 = run.verdicts[sel], run2.verdicts[sel2]
    assert v1 is not None and v2 is not None
    r2 = run2.history[sel2]
    second = (v2.n_violations == 0, -(r2.j_itm if r2.j_itm is not None else np.inf)) > (
        v1.n_violations == 0, -(rec.j_itm if rec.j_itm is not None else np.inf))
    merged = Run(radii=run.radii, known_good=run.known_good, floors=run.floors, history=run.history + run2.history,
                  solutions=run.solutions + run2.solutions, verdicts=run.verdicts + run2.verdicts,
                  termination=run.termination, message=run.message, check_s=run.check_s, anchor_ok=run2.anchor_ok)
    if second:
        merged.radii, merged.known_good, merged.floors = run2.radii, run2.known_good, run2.floors
        merged.termination = run2.termination
        merged.message = (f"{run2.message} (anchored phase, iterations {k0}..{k0 + len(run2.history) - 1}; the "
                          f"radius-only loop before it: {run.termination}, J under ITM {rec.j_itm:.1f}, "
                          f"{rec.verified_chain_steps} verified claim(s))")
        return merged, k0 + sel2
    merged.message = (f"{run.message}; an anchored phase (iterations {k0}..{k0 + len(run2.history) - 1}, "
                      f"{run2.termination}) found no better plan under ITM (J {r2.j_itm:.1f}, "
                      f"{r2.itm_chain_steps} steps with the chain up under ITM)")
    return merged, sel


def replan(
    scenario: "World | Scenario",
    state: Any,
    horizon_steps: int | None = None,
    settings: PlannerSettings | None = None,
    **kwargs: Any,
) -> Plan:
    """Receding-horizon planning from a mid-episode state.

    Args:
        state: ``(positions (n_p, 3), previous velocities (n_p, 3) or None, step i0)``: where the
            UAVs are at mission step ``i0`` and the velocity they flew into it (charged in the
            acceleration term, as the environment does).
        horizon_steps: steps to plan from ``i0`` (default: to the mission's end).
        settings, kwargs: as :func:`plan` (``r_con_m`` may be a whole mission's radii, e.g. a
            previous plan's ``r_con_m``: the window of the remaining steps is used).

    Returns:
        A plan whose ``positions_m[0]`` is the state's positions and ``step_offset = i0``.
    """
    return plan(scenario, settings, start_state=state, horizon_steps=horizon_steps, **kwargs)


def setup(
    scenario: "World | Scenario",
    settings: PlannerSettings | None,
    start_state: Any,
    horizon_steps: int | None,
    r_con_m: Any,
    link_model: Any,
) -> tuple[Problem, np.ndarray]:
    """The run's shared data and its initial radii ``(n_hops, N)``, metres."""
    world = as_world(scenario)
    sc = world.scenario
    s = settings if settings is not None else PlannerSettings()
    res = s.resolved(sc)
    n_p = sc.n_uavs
    state = StartState(sc.starts_m, None, 0) if start_state is None else StartState.coerce(start_state, n_p)
    base = instance_from_scenario(world, n_steps=horizon_steps, start_state=state)
    radii = radius_window(r_con_m, n_directed_hops(n_p), sc.n_steps, state.step, base.n_steps, res["r_con_init_m"])
    if np.any(radii < 0) or not np.all(np.isfinite(radii)):
        raise ValueError("r_con_m: radii must be finite and >= 0")
    options = milp_solve.SolverOptions(
        solver=s.solver, time_limit_s=s.time_limit_s, rel_gap=s.rel_gap, threads=s.threads, msg=s.msg, seed=s.seed
    )
    link = link_model if link_model is not None else world.link_model
    if r_con_m is None and s.free_space_radii:
        radii = np.maximum(radii, link_reach_m(link.l_max_db, float(sc.radio.itm.f_mhz), n_p)[:, None])
    return Problem(world, base, state, s, res, options, link), radii


def _solve_started(f: Callable[..., None], k: int, radii: np.ndarray, limit_s: float) -> None:
    """``f(k, R)``, or ``f(k, R, limit_s)`` when ``f`` takes a third argument (the solve's time limit)."""
    try:
        n = len(inspect.signature(f).parameters)
    except (TypeError, ValueError):
        n = 2
    if n >= 3:
        f(k, radii, limit_s)
    else:
        f(k, radii)


def _notify(on_iteration: Callable[[IterationRecord], None] | None, rec: IterationRecord) -> None:
    if on_iteration is not None:
        on_iteration(rec)


def out_of_time(s: PlannerSettings, k: int, elapsed_s: float) -> str:
    """Why no further solve may start (the time budget is used up), or "" (the first always starts)."""
    if s.total_time_limit_s is None or k == 0 or elapsed_s < s.total_time_limit_s:
        return ""
    return f"time budget of {s.total_time_limit_s:g} s used up after {k} iterations ({elapsed_s:.1f} s)"
