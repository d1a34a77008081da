"""Algorithm 3 of the paper: the iterative MILP + ITM path planner, and a receding-horizon replanner.

The loop (:func:`plan`), one MILP solve per iteration::

    R <- R_init everywhere                                         (section V-C: 4500 m)
    preprocess (Algorithms 1, 2 as configured)                     (IV-A)
    repeat
        solve the MILP with radii R (and from the 2nd iteration the bound (46) if configured),
            warm-started from the previous plan (the first from the constructive plan)   (IV-B)
        evaluate every directed hop of the plan at steps 1..N with ITM over the terrain   (IV-C)
        failing = hops the MILP claims (b~_pqi = 1, or the chain claimed at i) with L_pqi > L_max_pqi
        if no hop fails at a step where the chain is claimed: converged (no_chain if no step is claimed)
        shrink R at the failing (hop, step) pairs                                         (IV-D)
    until converged, some R_pqi reaches the minimum radius, the iteration cap or the time budget

Two radius rules:

- ``fixed`` (the paper's IV-D): ``R_pqi <- R_pqi - r_con``.
- ``adaptive`` (ours): where the failing hop was planned on (within ``r_con`` of) its radius, the
  radius is the problem: shrink ``R_pqi`` straight to the distance ratio that would remove the
  hop's excess loss ``e = L - L_max`` in free space, ``d 10^(-(e + m)/20)`` (``d = N_con(p_p - p_q)``
  the planned polyhedral hop length, ``m`` a small margin, dB; the slope 20 dB/decade is
  configurable), but by at most a fraction of ``d`` per update and never below the largest length at
  which ITM found this hop up at this step or its neighbours in an earlier iteration (a known-good
  radius: the new radius lies between the known-good and the known-bad one, a bisection-like
  step); and always at least ``r_con``. Where the hop was planned well inside its radius, its
  length is not the cause (terrain is): the rule cuts ``r_con``, exactly like the fixed rule, so
  the MILP keeps the freedom to move the hop elsewhere (cutting those straight below ``d`` gives
  the MILP no room to route the hop around the terrain; see docs/decisions.md). So the adaptive
  radius is never above the fixed rule's at a failing pair.

Both rules only ever decrease ``R``, and only where ITM failed a claimed hop.

Fast-forward (ours, both rules, ``fast_forward``): a hop that fails because of the terrain while it
lies well inside its radius keeps failing, with the same plan, until ``R`` has shrunk below its
planned length: the paper's rule then spends one solve per ``r_con`` on a problem whose optimum has
not changed (the feasible set shrinks but keeps the previous plan). The planner applies the rule
``k`` times in one update, ``k`` the number of cuts after which the first failing hop falls outside
its radius (:func:`fast_forward_steps`). With solves to optimality this returns what the paper's
loop returns, in fewer solves; each record says how many cuts its update made (``rule_steps``).

What the paper leaves open and we decide (documented in the output):

- The paper's IV-D text reads "if L <= L_max then R <- R - r": a typo; we shrink where L > L_max.
- The radius given to the solver is ``R - radius_margin_m``: SCIP's feasibility tolerance is
  relative (1e-6), i.e. up to 4.5 mm at R = 4500 m, and the environment's proxy, like the
  evaluator's, is exact (``N_con <= R``). With the margin a plan the solver places on the ball's
  surface is inside ``R`` exactly. Recorded radii are the nominal ``R``.
- The plan's velocities are the solver's clipped to the action box and projected onto the speed
  set exactly as the environment does (:func:`envs.core.command.project_to_speed_set`), and the
  positions integrated from them by eq. (2) in the environment's order: a replay reproduces them.
  The change from the solver's positions is reported (``dynamics_residual_m``, ~1e-6 m).
- Warm starts: each solve starts from the best (lowest J under the new model, violating no row)
  of the previous plan with its ``b~`` and ``b_chain`` recomputed for the new radii (the repair:
  hops now outside their radius are marked out, and the chain with them; everything else stays
  feasible, since only R changed), the previous plan *carried over* (its motion binaries fixed, a
  small MILP over the connectivity binaries and the continuous part moves the trajectory within
  that pattern so that hops which a short move brings back inside the new R keep the chain;
  ``carry_over_s``) and the constructive plan of :mod:`baselines.milp.constructive` (which aims
  its relay stops at the current R). Without the carry-over, the repaired plan often had lost the
  chain wherever R shrank, the constructive plan was picked, and the loop oscillated.
- A solver failure (infeasible, no solution, error) stops the loop; the plan returned is then the
  best earlier iteration by ``J`` under ITM, flagged. If (46) was in force and the solve is
  infeasible or found nothing, one retry without (46) is made first (``retry_without_chain_bound``).
- When the loop ends without converging (radius floor, iteration cap, time budget) the plan is the
  iteration with the lowest ``J`` under ITM (ties: the latest) among those the evaluator finds no
  violation in (any, if every one has a violation), flagged ``not converged``. A converged run
  returns its last iteration.
- A plan that claims no chain step has nothing that could fail ITM: its run ends as ``no_chain``,
  not ``converged``, and the message gives the steps with the chain up under ITM of the plan and of
  the straight-line relay heuristic. Before the first solve of a whole mission the planner checks
  whether any chain can close (``no_chain_check``): not even in free space, or under ITM at none
  of some thousands of placements and never along the heuristic's flight; then it plans without a
  chain (every radius 0) in one solve instead of shrinking radii until the budget is spent.
- Anchored claims (ours, ``anchors``; :mod:`baselines.anchors`): the MILP may also claim the chain
  with every UAV in a box about the straight-line relay heuristic's ITM-verified positions; the
  first solve starts from the heuristic's flight, later solves rank their starts by J under ITM,
  and an anchored claim that ITM refutes forbids anchored claims at its step from then on.
- Every plan is checked by the evaluator (:func:`envs.mission.evaluate.score`) as the environment
  would fly it; the returned plan's violations, if any, are flagged.

The steps of :func:`plan` are functions of their own, in the order they run: :func:`_setup`,
:func:`_no_chain_reason`, :func:`_out_of_time` (the time budget), :func:`_solve_with_retry` (the
bound (46) by :func:`_chain_bound`, the model by :func:`_build`, the warm start by
:func:`_best_start`, the retry without (46)), :func:`_verify` (the ITM check), :func:`_convergence`,
:func:`_update_radii` (fast-forward and the radius rule), :func:`_radius_floor`, :func:`_select`
(the plan to return) and :func:`_assemble`.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

import baselines.milp.solve as milp_solve
from baselines.milp.constructive import constructive_start
from baselines.milp.instance import MILPInstance
from baselines.milp.model import MILPModel, build_model
from envs.core.chain import directed_hops, n_directed_hops
from envs.mission.cost import CostTerms
from envs.mission.evaluate import Score, score
from envs.mission.trajectory import flown_velocities, integrate_positions
from envs.mission.world import World, as_world

from .anchors import HeuristicFlight, anchor_boxes, fly_straight_line, refuted_anchor_steps
from .link_floors import hop_distances_m, obstructed, raise_floors
from .plan import IterationRecord, Plan
from .planner_settings import (
    AdaptiveSettings,
    PlannerConfigError,
    PlannerDefaultsError,
    PlannerError,
    PlannerSettings,
    load_planner_settings,
    settings_from_dict,
    shipped_defaults,
)
from .radius_rules import adaptive_rule, fast_forward_steps, fixed_rule
from .scenario_instance import StartState, instance_from_scenario, radius_window

if TYPE_CHECKING:  # pragma: no cover
    from baselines.milp.diagnose import Diagnosis
    from envs.scenario.model import Scenario

__all__ = [
    "PlannerError",
    "PlannerConfigError",
    "PlannerDefaultsError",
    "NoPlanError",
    "AdaptiveSettings",
    "PlannerSettings",
    "load_planner_settings",
    "shipped_defaults",
    "settings_from_dict",
    "plan",
    "replan",
    "fixed_rule",
    "adaptive_rule",
    "fast_forward_steps",
    "free_space_reach_m",
    "TERMINATIONS",
]

TERMINATIONS = ("converged", "no_chain", "radius_exhausted", "iteration_cap", "time_budget", "solver_failure", "interrupted")
"""Reason codes of :attr:`Plan.termination` (``no_chain``: no claimed hop fails because the plan claims
no chain step at all; ``interrupted``: stopped on request, see ``should_stop``)."""


class NoPlanError(PlannerError):
    """The solver produced no plan at all (first iteration failed). ``history`` holds the records;
    ``diagnosis`` says why, when the first solve was infeasible (None otherwise)."""

    def __init__(self, message: str, history: list[IterationRecord], diagnosis: "Diagnosis | None" = None):
        super().__init__(message)
        self.history = history
        self.diagnosis = diagnosis


# --------------------------------------------------------------------------------------------
# The loop
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Problem:
    """What every iteration of one run shares: the world, the MILP instance without radii, the
    settings and their resolved values, the solver options and the link model."""

    world: World
    base: MILPInstance
    state: StartState
    settings: PlannerSettings
    resolved: dict[str, Any]
    options: milp_solve.SolverOptions
    link: Any
    models: dict[str, MILPModel] = field(default_factory=dict)
    """The run's MILP, kept between solves when ``settings.reuse_model`` (key ``"milp"``)."""
    _flight: HeuristicFlight | None = None
    _flight_polished: tuple[np.ndarray, np.ndarray] | None = None
    anchor_box_m: np.ndarray | None = None
    """``(n_p, 2, 3)`` the run's anchor boxes (:mod:`baselines.anchors`), None: none."""

    @property
    def flight(self) -> HeuristicFlight:
        """The straight-line relay heuristic's whole mission under ITM (flown once per run)."""
        if self._flight is None:
            object.__setattr__(self, "_flight", fly_straight_line(self.world))  # a cache on a frozen record
        assert self._flight is not None
        return self._flight

    @property
    def i0(self) -> int:
        """The mission step of the plan's first position."""
        return self.state.step

    @property
    def n_steps(self) -> int:
        """The plan's horizon ``N`` (steps)."""
        return self.base.n_steps

    @property
    def step_m(self) -> float:
        """``r_con`` of the fixed rule, metres."""
        return float(self.resolved["r_con_step_m"])


@dataclass(frozen=True)
class _Solve:
    """One MILP solve of an iteration: its solution, what it started from, its build time (model
    and warm start, seconds) and the part of it spent on the warm start, its note and the bound
    (46) in force (None: off)."""

    solution: milp_solve.MILPSolution
    warm_start: str
    build_s: float
    start_s: float
    note: str
    j_chain_bound: float | None


@dataclass(frozen=True)
class _Verdict:
    """The check of one plan by the evaluator (:func:`envs.mission.evaluate.score`), per-hop arrays
    ``(n_hops, T)`` in the MILP's layout.

    Attributes:
        positions, velocities: the plan as the environment flies it, ``(T+1, n_p, 3)`` m and
            ``(T, n_p, 3)`` m/s.
        residual_m: largest change from the solver's positions, metres.
        hop_up, margin_db, hop_norm_m: ITM verdict, ``L_max - L`` (dB) and polyhedral hop length (m).
        loss_db: ITM's basic transmission loss of every hop (dB).
        chain_itm: ``(T,)`` chain up under ITM.
        score: the evaluator's score (costs, violations) of the plan.
    """

    positions: np.ndarray
    velocities: np.ndarray
    residual_m: float
    hop_up: np.ndarray
    margin_db: np.ndarray
    hop_norm_m: np.ndarray
    chain_itm: np.ndarray
    score: Score
    loss_db: np.ndarray

    @property
    def cost_itm(self) -> CostTerms:
        return self.score.costs_itm

    @property
    def cost_proxy(self) -> CostTerms:
        return self.score.costs_proxy

    @property
    def n_violations(self) -> int:
        """UAV-steps that break a rule of the evaluator (area, no-fly, collision, ground, crash) or
        fly outside the speed set."""
        return int(sum(self.score.violation_counts.values())) + int(np.count_nonzero(self.score.speed_infeasible))


@dataclass
class _Run:
    """The loop's state: one record, solution and verdict per iteration (None for a failed solve),
    the radii and link floors ``(n_p, N)`` of the next solve, the known-good hop lengths of the adaptive rule and, once the loop
    has ended, why; ``check_s``: wall time (s) of the no-chain check before the first solve."""

    radii: np.ndarray
    known_good: np.ndarray
    floors: np.ndarray
    history: list[IterationRecord] = field(default_factory=list)
    solutions: list[milp_solve.MILPSolution | None] = field(default_factory=list)
    verdicts: list[_Verdict | None] = field(default_factory=list)
    termination: str = "iteration_cap"
    message: str = ""
    check_s: float = 0.0
    anchor_ok: np.ndarray | None = None
    """``(N,)`` bool: steps at which anchored claims are still allowed (None: no anchors)."""

    def last_solution(self) -> milp_solve.MILPSolution | None:
        """The latest solution with a plan (the next warm start)."""
        return next((s for s in reversed(self.solutions) if s is not None), None)

    def add(
        self, rec: IterationRecord, sol: milp_solve.MILPSolution, verdict: _Verdict | None, neighbour_steps: int
    ) -> None:
        """Keep an iteration (a failed solve: ``verdict`` None) and, from its ITM verdict, the hop
        lengths at which ITM passed (the adaptive rule's known-good radii, spread over
        ``neighbour_steps`` steps either side)."""
        self.history.append(rec)
        self.solutions.append(sol if verdict is not None else None)
        self.verdicts.append(verdict)
        if verdict is not None:
            ok_len = np.where(verdict.hop_up, verdict.hop_norm_m, -np.inf)
            self.known_good = np.maximum(self.known_good, _spread(ok_len, neighbour_steps))

    def stop(self, termination: str, message: str) -> None:
        self.termination, self.message = termination, message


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
        on_solve_start: called as ``f(iteration, R)`` before each solve (progress display).
        on_iteration: called with each :class:`IterationRecord` once its ITM check is done.
        should_stop: asked before each solve; True ends the loop with termination
            ``interrupted`` (as does a solve that SCIP stopped on Ctrl-C), returning the best plan so far.

    Raises:
        NoPlanError: the first solve gave no plan (status in the message).
        KeyboardInterrupt: interrupted before any plan existed.
        ValueError: a bad start state or radius array.
    """
    t_start = time.perf_counter()
    problem, radii = _setup(scenario, settings, start_state, horizon_steps, r_con_m, link_model)
    run = _new_run(problem, radii)
    t_check = time.perf_counter()
    reason = _no_chain_reason(problem)
    run.check_s = time.perf_counter() - t_check
    if reason:
        # no chain can close: plan without one (radii 0: no hop can be claimed), in one solve
        run.radii = np.zeros_like(radii)
    calls = (on_solve_start, on_iteration, should_stop)
    _loop(problem, run, reason, t_start, 0, calls)
    if not any(v is not None for v in run.verdicts):
        raise _no_plan(run, problem)
    sel = _select(run)
    if not reason:
        run, sel = _anchored_phase(problem, run, sel, radii, t_start, calls)
    return _assemble(problem, run, sel, time.perf_counter() - t_start)


def _new_run(problem: _Problem, radii: np.ndarray) -> _Run:
    return _Run(radii=radii.copy(), known_good=np.full(radii.shape, -np.inf),
                floors=np.zeros((problem.base.n_uav, problem.n_steps)))


_Callbacks = tuple[Callable[[int, np.ndarray], None] | None, Callable[[IterationRecord], None] | None, Callable[[], bool] | None]


def _loop(problem: _Problem, run: _Run, reason: str, t_start: float, k0: int, calls: _Callbacks) -> None:
    """Algorithm 3's loop from iteration ``k0`` (module docstring), into ``run``: until converged,
    a radius at the floor, the iteration cap or the time budget (both counted from the run's start
    ``t_start``, over every phase), a solver failure or an interrupt."""
    s = problem.settings
    on_solve_start, on_iteration, should_stop = calls
    for k in range(k0, s.max_iterations):
        if should_stop is not None and should_stop():
            run.stop("interrupted", f"interrupted after {k} iteration(s)")
            return
        over = _out_of_time(s, k, time.perf_counter() - t_start)
        if over:
            run.stop("time_budget", over)
            return
        if on_solve_start is not None:
            on_solve_start(k, run.radii)
        solved = _solve_with_retry(problem, run.radii, run.floors, run.anchor_ok, run.last_solution())
        sol = solved.solution
        if sol.solver_status == "userinterrupt":  # SCIP caught a Ctrl-C itself and cut the solve short
            run.stop("interrupted", f"interrupted (Ctrl-C) during the solve of iteration {k}")
            return
        rec = _record(k, run.radii, run.floors, solved, s)
        rec.anchor_steps_allowed = int(run.anchor_ok.sum()) if run.anchor_ok is not None else 0
        verdict = _verify(problem, rec, sol, run.radii) if sol.has_solution else None
        refuted = _refute_anchors(run, rec, sol) if verdict is not None else None
        run.add(rec, sol, verdict, s.adaptive.neighbour_steps)
        if verdict is None:
            _notify(on_iteration, rec)
            run.stop("solver_failure", f"iteration {k}: the solver returned {sol.status!r}" + (f" ({sol.message})" if sol.message else ""))
            return
        if rec.n_failing_chain == 0:
            _notify(on_iteration, rec)
            run.stop(*_convergence(problem, rec, reason))
            return
        run.floors, radius_failing = _update_floors(problem, run.floors, rec, verdict)
        r_new = _update_radii(problem, run.radii, rec, radius_failing, verdict, run.known_good,
                              fast_forward=refuted is None or not refuted.any())
        _notify(on_iteration, rec)
        floor = _radius_floor(problem, r_new, run.radii, rec, k)
        run.radii = r_new
        if floor:
            run.stop("radius_exhausted", floor)
            return
    last = run.history[-1] if run.history else None
    run.stop("iteration_cap", f"iteration cap of {s.max_iterations} reached; "
             f"{last.n_failing_chain if last else '?'} claimed hop(s) still fail ITM")


def _anchored_phase(problem: _Problem, run: _Run, sel: int, radii: np.ndarray, t_start: float,
                    calls: _Callbacks) -> tuple[_Run, int]:
    """The anchored phase (:mod:`baselines.anchors`; whole missions only): when the loop's plan holds
    no ITM-verified claim while the straight-line heuristic's flight has the chain up under ITM, run the loop again
    with anchor boxes, within what is left of the iteration cap and the time budget, and return the
    better plan under ITM (no violation first, then the lower J under ITM; ties: the first phase's).
    Returns the run to assemble (both phases' records, numbered on) and its selected iteration."""
    s = problem.settings
    rec = run.history[sel]
    k0 = len(run.history)
    # the heuristic flies the whole mission: its boxes and flight mean nothing to a window
    whole_mission = problem.i0 == 0 and problem.n_steps == problem.world.scenario.n_steps
    if (not s.anchors.enabled or not whole_mission or run.termination == "interrupted" or rec.verified_chain_steps > 0
            or k0 >= s.max_iterations or _out_of_time(s, k0, time.perf_counter() - t_start)):
        return run, sel
    if problem.flight.steps_chain_up_itm == 0:
        return run, sel
    boxes = anchor_boxes(problem.flight, s.anchors)
    if boxes is None:
        return run, sel
    problem.models.clear()  # the first phase's MILP is done with: free it before the anchored one is built
    anchored = dataclasses.replace(problem, models={}, anchor_box_m=boxes)
    run2 = _new_run(problem, radii)
    run2.anchor_ok = np.ones(problem.n_steps, dtype=bool)
    _loop(anchored, run2, "", t_start, k0, calls)
    good = [j for j, v in enumerate(run2.verdicts) if v is not None]
    if not good:
        run.message += f"; an anchored phase found no plan ({run2.termination}: {run2.message})"
        return run, sel
    sel2 = _select(run2)
    v1, v2 = run.verdicts[sel], run2.verdicts[sel2]
    assert v1 is not None and v2 is not None
    r2 = run2.history[sel2]
    second = (v2.n_violations == 0, -(r2.j_itm if r2.j_itm is not None else np.inf)) > (
        v1.n_violations == 0, -(rec.j_itm if rec.j_itm is not None else np.inf))
    merged = _Run(radii=run.radii, known_good=run.known_good, floors=run.floors, history=run.history + run2.history,
                  solutions=run.solutions + run2.solutions, verdicts=run.verdicts + run2.verdicts,
                  termination=run.termination, message=run.message, check_s=run.check_s, anchor_ok=run2.anchor_ok)
    if second:
        merged.radii, merged.known_good, merged.floors = run2.radii, run2.known_good, run2.floors
        merged.termination = run2.termination
        merged.message = (f"{run2.message} (anchored phase, iterations {k0}..{k0 + len(run2.history) - 1}; the "
                          f"radius-only loop before it: {run.termination}, J under ITM {rec.j_itm:.1f}, no verified claim)")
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


# --------------------------------------------------------------------------------------------
# The steps of the loop
# --------------------------------------------------------------------------------------------


def _setup(
    scenario: "World | Scenario",
    settings: PlannerSettings | None,
    start_state: Any,
    horizon_steps: int | None,
    r_con_m: Any,
    link_model: Any,
) -> tuple[_Problem, np.ndarray]:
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
        radii = np.maximum(radii, _link_reach_m(link.l_max_db, float(sc.radio.itm.f_mhz), n_p)[:, None])
    return _Problem(world, base, state, s, res, options, link), radii


def _notify(on_iteration: Callable[[IterationRecord], None] | None, rec: IterationRecord) -> None:
    if on_iteration is not None:
        on_iteration(rec)


def _out_of_time(s: PlannerSettings, k: int, elapsed_s: float) -> str:
    """Why no further solve may start (the time budget is used up), or "" (the first always starts)."""
    if s.total_time_limit_s is None or k == 0 or elapsed_s < s.total_time_limit_s:
        return ""
    return f"time budget of {s.total_time_limit_s:g} s used up after {k} iterations ({elapsed_s:.1f} s)"


def _no_chain_reason(problem: _Problem) -> str:
    """Why the run plans without a chain from the start, or "" (the usual loop).

    Off for a receding-horizon window and when ``settings.no_chain_check`` is false. A chain is
    ruled out when it cannot close even in free space (:func:`_free_space_reach_km`: a proof), or
    when ITM closes it nowhere among :func:`_candidate_chains` (relays about the stations' line and
    at random over the area) and the straight-line relay heuristic never has it up (a search: a
    chain that only rare placements close could be missed; the message says which test decided).
    """
    if problem.i0 != 0 or not problem.settings.no_chain_check:
        return ""
    sc = problem.world.scenario
    st = problem.world.stations_m
    span_km = float(np.hypot(*(st[1, :2] - st[0, :2]))) / 1000.0
    reach_km = _free_space_reach_km(problem)
    if reach_km < span_km:
        return (
            f"no chain can close: at {sc.radio.itm.f_mhz:g} MHz its {sc.n_uavs + 1} links reach at most "
            f"{reach_km:.2f} km in all even in free space (+{FREE_SPACE_ALLOWANCE_DB:g} dB), the stations are "
            f"{span_km:.2f} km apart"
        )
    cands = _candidate_chains(problem)
    if _any_chain_closes(problem, cands):
        return ""
    line = _straight_line_chain_steps(problem)
    if not line.startswith("0 "):
        return ""
    return (
        f"no chain found under ITM: none of {cands.shape[0]} relay placements (about the stations' line and "
        f"at random over the area) closes it, and the straight-line relay heuristic has it up at {line}"
    )


FREE_SPACE_ALLOWANCE_DB = 10.0
"""How far below free space (dB) :func:`_free_space_reach_km` lets ITM's loss fall on any link."""


def free_space_reach_m(l_max_db: np.ndarray, f_mhz: float, allowance_db: float = 0.0) -> np.ndarray:
    """The distance (m) at which the free-space loss ``32.45 + 20 log10 f_MHz + 20 log10 d_km``
    less ``allowance_db`` reaches each budget ``l_max_db`` (dB, any shape; result of the same shape)."""
    l_max = np.asarray(l_max_db, dtype=np.float64)
    return 1000.0 * 10.0 ** ((l_max + allowance_db - 32.45 - 20.0 * np.log10(f_mhz)) / 20.0)


def _link_reach_m(l_max_db: np.ndarray, f_mhz: float, n_p: int, allowance_db: float = 0.0) -> np.ndarray:
    """Per directed hop ``(n_hops,)``, the free-space reach (m) of its link: the smaller of its
    own and its reverse's (a chain needs both directions of every link)."""
    reach = free_space_reach_m(l_max_db, f_mhz, allowance_db)
    hops = directed_hops(n_p)
    index = {h: j for j, h in enumerate(hops)}
    return np.array([min(reach[j], reach[index[(q, p)]]) for j, (p, q) in enumerate(hops)])


def _free_space_reach_km(problem: _Problem) -> float:
    """An upper bound on the horizontal span of a chain that closes, km.

    Every link of the chain (base - UAV 1 - ... - target) must close its budget both ways, so its
    length is at most its free-space reach with :data:`FREE_SPACE_ALLOWANCE_DB` (which covers
    ITM's line-of-sight losses below free space); the sum over the links bounds the span.
    """
    sc = problem.world.scenario
    reach = _link_reach_m(problem.link.l_max_db, float(sc.radio.itm.f_mhz), sc.n_uavs, FREE_SPACE_ALLOWANCE_DB)
    return float(reach.sum()) / 2000.0  # each link appears as two directed hops


def _candidate_chains(problem: _Problem, n_random: int = 4000) -> np.ndarray:
    """Chain placements to try under ITM, ``(m, n_p + 2, 3)`` node positions (m), base first.

    Structured ones: relays at fractions ``t_j^g`` of the way from base to target (``t_j = j /
    (n_p + 1)``, ``g`` in 0.8, 1, 1.25), bowed sideways by ``b sin(pi t_j)`` (``b`` in 0, +-0.2,
    +-0.4 of the stations' distance), at the ceiling less 1 m; then ``n_random`` placements drawn
    (seeded, so the check is deterministic) uniformly over the area, each relay between
    ``ground + d_TIN`` and the ceiling less 1 m. Clipped into the area.
    """
    sc = problem.world.scenario
    st = problem.world.stations_m
    a = sc.area
    n_p = sc.n_uavs
    z_top = a.z_max - 1.0
    d = st[1, :2] - st[0, :2]
    side = np.array([-d[1], d[0]])
    t = np.arange(1, n_p + 1) / (n_p + 1)
    xy = []
    for g in (0.8, 1.0, 1.25):
        for b in (0.0, 0.2, -0.2, 0.4, -0.4):
            tj = t**g
            xy.append(st[0, :2][None, :] + tj[:, None] * d[None, :] + (b * np.sin(np.pi * tj))[:, None] * side[None, :])
    rng = np.random.default_rng(0)
    xy = np.concatenate([np.stack(xy), rng.uniform([a.x_min, a.y_min], [a.x_max, a.y_max], size=(n_random, n_p, 2))])
    xy[..., 0] = np.clip(xy[..., 0], a.x_min, a.x_max)
    xy[..., 1] = np.clip(xy[..., 1], a.y_min, a.y_max)
    ground = problem.world.terrain.height(xy[..., 0].ravel(), xy[..., 1].ravel()).reshape(xy.shape[:2])
    z = np.full(xy.shape[:2], z_top)
    lo = np.minimum(ground[-n_random:] + float(sc.safety.d_tin_m), z_top)
    z[-n_random:] = rng.uniform(lo, z_top)
    m = xy.shape[0]
    relays = np.concatenate([xy, z[..., None]], axis=2)
    return np.concatenate([np.repeat(st[None, :1], m, 0), relays, np.repeat(st[None, 1:], m, 0)], axis=1)


def _any_chain_closes(problem: _Problem, nodes_m: np.ndarray, batch: int = 1000) -> bool:
    """Whether ITM closes every directed hop of some placement ``nodes_m (m, n_p + 2, 3)``,
    evaluated ``batch`` placements at a time (stops at the first that closes)."""
    for i in range(0, nodes_m.shape[0], batch):
        if np.any(problem.link.evaluate(nodes_m[i : i + batch]).chain_up):
            return True
    return False


def _chain_bound(problem: _Problem, prev: milp_solve.MILPSolution | None) -> float | None:
    """The bound (46) after a first plan: J_chain of the previous plan + gamma eps_chain (None: off,
    or no previous plan)."""
    eps = problem.resolved["epsilon_chain"]
    if eps is None or prev is None or prev.cost_terms is None:
        return None
    return float(prev.cost_terms.chain) + float(problem.world.scenario.milp.gamma_chain) * int(eps)


def _solve_with_retry(
    problem: _Problem, radii: np.ndarray, floors: np.ndarray, anchor_ok: np.ndarray | None,
    prev: milp_solve.MILPSolution | None,
) -> _Solve:
    """Solve under the bound (46) if in force; if that finds no plan, once more without it."""
    j_bound = _chain_bound(problem, prev)
    first = _solve_once(problem, radii, floors, anchor_ok, j_bound, prev)
    if first.solution.has_solution or j_bound is None or not problem.settings.retry_without_chain_bound:
        return first
    again = _solve_once(problem, radii, floors, anchor_ok, None, prev)
    note = f"with (46) J_chain <= {j_bound:g}: {first.solution.status}; retried without (46)"
    return _Solve(again.solution, again.warm_start, first.build_s + again.build_s, first.start_s + again.start_s,
                  note + (f"; {again.note}" if again.note else ""), None)


def _build(problem: _Problem, inst: MILPInstance) -> MILPModel:
    """The MILP of one iteration (``inst`` carries its radii and bound (46)): the run's model with
    those two changed in place when ``reuse_model`` (the first solve builds it), else a new one."""
    s = problem.settings
    model = problem.models.get("milp") if s.reuse_model else None
    if model is None:
        model = build_model(inst, formulation=s.formulation, preprocess_comm=s.preprocess_comm,
                            preprocess_tin=s.preprocess_tin)
        if s.reuse_model:
            problem.models["milp"] = model
        return model
    model.set_radii(inst.r_con_m)
    model.set_chain_bound(inst.j_chain_max)
    model.set_link_floors(inst.link_floor_m)
    model.set_anchor_steps(inst.anchor_steps)
    return model


def _solve_once(
    problem: _Problem, radii: np.ndarray, floors: np.ndarray, anchor_ok: np.ndarray | None, j_bound: float | None,
    prev: milp_solve.MILPSolution | None,
) -> _Solve:
    """Build the MILP for ``radii`` (less the margin), the link ``floors``, the anchor boxes at the
    steps ``anchor_ok`` and ``j_bound``, pick its warm start, solve it."""
    s = problem.settings
    anchored = problem.anchor_box_m is not None
    inst = problem.base.replace(r_con_m=np.maximum(radii - s.radius_margin_m, 0.0), j_chain_max=j_bound,
                                link_floor_m=floors if s.link_floors.enabled else None,
                                anchor_box_m=problem.anchor_box_m if anchored else None,
                                anchor_steps=anchor_ok if anchored else None)
    t0 = time.perf_counter()
    model = _build(problem, inst)
    t1 = time.perf_counter()
    warm, label, note = None, "none", ""
    if s.warm_start:
        use_flight = anchored and s.anchors.warm_start and problem.i0 == 0
        extra = _heuristic_starts(problem, model, first=prev is None) if use_flight else []
        judge = _itm_judge(problem, model, radii) if anchored else None
        warm, label, note = _best_start(model, inst, prev, s.carry_over_s, extra, judge)
    t2 = time.perf_counter()
    sol = milp_solve.solve(model, problem.options, warm_start=warm)
    if sol.warm_start and sol.warm_start_violations:
        label += f", {sol.warm_start_violations} violated rows"
    if not sol.has_solution and warm is not None and sol.status == "error" and "warm start" in sol.message:
        # a start the solver interface rejects: solve cold rather than fail
        note = (note + "; " if note else "") + sol.message + "; solved without a warm start"
        sol = milp_solve.solve(model, problem.options, warm_start=None)
        label = "none"
    return _Solve(sol, label, t2 - t0, t2 - t1, note, j_bound)


def _record(k: int, radii: np.ndarray, floors: np.ndarray, solved: _Solve, s: PlannerSettings) -> IterationRecord:
    """The iteration's record, with what the solver returned (the ITM check fills in the rest)."""
    sol = solved.solution
    rec = IterationRecord(
        index=k,
        r_con_m=radii.copy(),
        link_floor_m=floors.copy() if s.link_floors.enabled else None,
        status=sol.status,
        objective=sol.objective,
        bound=sol.bound,
        gap=sol.gap,
        time_limit_s=s.time_limit_s,
        rel_gap_target=s.rel_gap,
        build_time_s=solved.build_s,
        start_time_s=solved.start_s,
        solve_time_s=float(sol.solve_time_s),
        j_chain_bound=solved.j_chain_bound,
        warm_start=solved.warm_start,
        note="; ".join(x for x in (solved.note, sol.message) if x),
    )
    if sol.has_solution:
        rec.cost_solver = sol.cost_terms.as_dict() if sol.cost_terms is not None else {}
        rec.b_con = np.asarray(sol.b_con, dtype=np.int8)
        rec.b_chain = np.asarray(sol.b_chain, dtype=np.int8)
        rec.b_anchor = np.asarray(sol.b_anchor, dtype=np.int8) if sol.b_anchor is not None else None
    return rec


def _verify(problem: _Problem, rec: IterationRecord, sol: milp_solve.MILPSolution, radii: np.ndarray) -> _Verdict:
    """The ITM check of every directed hop at every step (IV-C), written into ``rec``."""
    t0 = time.perf_counter()
    v = _check(problem, sol, radii)
    rec.itm_time_s = time.perf_counter() - t0
    rec.positions_m, rec.velocities_mps = v.positions, v.velocities
    rec.hop_up_itm, rec.margin_db, rec.hop_norm_m = v.hop_up, v.margin_db, v.hop_norm_m
    rec.j_itm, rec.j_proxy = v.cost_itm.total, v.cost_proxy.total
    claimed_chain = rec.b_chain > 0
    failing = ((rec.b_con > 0) | claimed_chain[None, :]) & ~v.hop_up
    rec.failing = failing
    rec.n_failing = int(failing.sum())
    rec.n_failing_chain = int(failing[:, claimed_chain].sum())
    rec.claimed_chain_steps = int(claimed_chain.sum())
    rec.itm_chain_steps = int(v.chain_itm.sum())
    rec.verified_chain_steps = int((claimed_chain & v.chain_itm).sum())
    return v


def _refute_anchors(run: _Run, rec: IterationRecord, sol: milp_solve.MILPSolution) -> np.ndarray | None:
    """Count the iteration's anchored claims and forbid anchored claims, from the next solve on, at
    the steps where ITM refuted one (:func:`baselines.anchors.refuted_anchor_steps`). Returns those
    steps ``(N,)`` (None without anchors)."""
    if run.anchor_ok is None or sol.b_anchor is None:
        return None
    refuted = refuted_anchor_steps(sol.b_anchor, rec.b_chain, rec.failing)
    rec.anchored_claims = int(np.count_nonzero((sol.b_anchor > 0) & (rec.b_chain > 0)))
    rec.anchor_steps_refuted = int(np.count_nonzero(refuted))
    run.anchor_ok = run.anchor_ok & ~refuted
    return refuted


def _convergence(problem: _Problem, rec: IterationRecord, no_chain_reason: str) -> tuple[str, str]:
    """Termination and message of a loop in which no claimed hop fails: ``converged``, or
    ``no_chain`` when the plan claims no chain step at all (nothing claimed, nothing failed)."""
    k = rec.index
    if rec.claimed_chain_steps > 0:
        return "converged", (
            f"converged after {k + 1} iteration(s): every hop of the {rec.claimed_chain_steps} step(s) "
            f"with a claimed chain meets its ITM budget"
        )
    line = _straight_line_chain_steps(problem)
    why = no_chain_reason or "the MILP claims a chain at no step at these radii"
    return "no_chain", (
        f"no chain after {k + 1} iteration(s): {why}; the plan's chain is up under ITM at "
        f"{rec.itm_chain_steps} of {problem.n_steps} steps, the straight-line relay heuristic's at {line}"
    )


def _straight_line_chain_steps(problem: _Problem) -> str:
    """Steps with the chain up under ITM when the straight-line relay heuristic flies the mission
    (``"k of N"``; not run for a receding-horizon window)."""
    if problem.i0 != 0:
        return "(not run for a window)"
    f = problem.flight
    return f"{f.steps_chain_up_itm} of {f.chain_up_itm.shape[0]} steps"


def _update_floors(problem: _Problem, floors: np.ndarray, rec: IterationRecord, v: _Verdict) -> tuple[np.ndarray, np.ndarray]:
    """The link floors after this iteration (:mod:`baselines.link_floors`) and the failing pairs
    given to the radius rule: the hops that are too long rather than obstructed, and obstructed
    ones that failed again although their UAVs had floors (or floors at the cap). The record gets
    how many floors rose and the largest rise."""
    lf = problem.settings.link_floors
    failing = np.asarray(rec.failing, dtype=bool)
    if not lf.enabled or not failing.any():
        return floors, failing
    sc = problem.world.scenario
    dist = hop_distances_m(v.positions[1:], problem.world.stations_m)
    blocked = failing & obstructed(v.loss_db, dist, float(sc.radio.itm.f_mhz), lf.excess_db)
    z_cap = float(sc.area.z_max) - lf.ceiling_margin_m
    new, again = raise_floors(floors, blocked, v.positions[1:, :, 2], z_cap, lf)
    rec.n_floors_raised = int(np.count_nonzero(new > floors))
    rec.floor_raise_max_m = float(np.max(new - floors)) if rec.n_floors_raised else 0.0
    return new, (failing & ~blocked) | again


def _update_radii(
    problem: _Problem, radii: np.ndarray, rec: IterationRecord, failing: np.ndarray, v: _Verdict, known_good: np.ndarray,
    fast_forward: bool = True,
) -> np.ndarray:
    """The radii after this iteration (IV-D) at the ``failing`` pairs left to the radius rule: the
    rule, ``rule_steps`` times at once when fast-forward applies (not after anchored claims were
    refuted: the next solve forbids them, so the plan changes); the record gets how many radii
    changed and by how much."""
    s, step_m = problem.settings, problem.step_m
    ff = s.fast_forward and fast_forward
    k_ff = fast_forward_steps(radii, failing, v.hop_norm_m, step_m, s.radius_margin_m) if ff else 1
    rec.rule_steps = k_ff
    if s.rule == "fixed" or k_ff > 1:
        # k_ff > 1: every failing hop lies inside R - r_con, where the adaptive rule cuts r_con too
        r_new = fixed_rule(radii, failing, k_ff * step_m)
    else:
        r_new = adaptive_rule(radii, failing, v.hop_norm_m, -v.margin_db, known_good, s.adaptive, step_m)
    changed = r_new < radii
    rec.n_r_changed = int(changed.sum())
    rec.r_shrink_max_m = float(np.max(radii - r_new)) if rec.n_r_changed else 0.0
    return r_new


def _radius_floor(problem: _Problem, r_new: np.ndarray, radii: np.ndarray, rec: IterationRecord, k: int) -> str:
    """Why the loop stops because an update took a radius to the floor, or ""."""
    hit = (r_new <= problem.settings.min_radius_m) & (r_new < radii)
    if not np.any(hit):
        return ""
    h, i = np.argwhere(hit)[0]
    p_, q_ = directed_hops(problem.world.scenario.n_uavs)[h]
    return (
        f"radius exhausted after {k + 1} iteration(s): R[{p_}->{q_}, step {i + 1 + problem.i0}] = "
        f"{r_new[h, i]:.1f} m <= min radius {problem.settings.min_radius_m:g} m; "
        f"{rec.n_failing_chain} claimed hop(s) still fail ITM"
    )


def _no_plan(run: _Run, problem: _Problem) -> Exception:
    """What a run without any plan raises: KeyboardInterrupt if it was interrupted, else a
    :class:`NoPlanError` that carries :func:`baselines.milp.diagnose.diagnose` of the instance
    when the first solve was infeasible."""
    if run.termination == "interrupted":
        return KeyboardInterrupt(run.message)
    from baselines.milp.diagnose import diagnose

    infeasible = bool(run.history) and run.history[0].status == "infeasible"
    uavs = [u.name for u in problem.world.scenario.uavs]
    diag = diagnose(problem.base, uav_names=uavs) if infeasible else None
    return NoPlanError(f"no plan: {run.message}" + (f"; {diag.summary()}" if diag else ""), run.history, diag)


def _select(run: _Run) -> int:
    """The iteration whose plan is returned (at least one iteration has a plan): the last one of a
    converged (or chain-less) run; otherwise the lowest J under ITM (ties: the latest). Plans the
    evaluator finds a violation in are chosen only when no other plan exists."""
    good = [j for j, v in enumerate(run.verdicts) if v is not None]
    if run.termination in ("converged", "no_chain"):
        return good[-1]
    valid = [j for j in good if run.verdicts[j].n_violations == 0] or good  # type: ignore[union-attr]
    return min(valid, key=lambda j: (run.history[j].j_itm, -j))


def _flags(run: _Run, sel: int, v: _Verdict) -> list[str]:
    """What a user must know about the returned plan."""
    flags: list[str] = []
    if run.termination not in ("converged", "no_chain"):
        flags.append(f"not converged ({run.termination}): plan of iteration {sel}, the lowest J under ITM")
    if run.termination == "no_chain":
        flags.append(f"no chain: {run.message}")
    if run.termination == "solver_failure":
        flags.append(f"solver failure: {run.message}")
    hit = [r.index for r in run.history if r.status == "feasible"]
    if hit:
        flags.append(f"time limit hit (status feasible, gap not closed) at iteration(s) {hit}")
    rec = run.history[sel]
    if rec.n_failing_chain:
        flags.append(f"{rec.n_failing_chain} hop(s) at claimed chain steps fail ITM in the returned plan")
    if v.n_violations:
        counts = {k: n for k, n in v.score.violation_counts.items() if n}
        n_speed = int(np.count_nonzero(v.score.speed_infeasible))
        if n_speed:
            counts["speed set"] = n_speed
        flags.append("the evaluator finds violations in the returned plan: " + ", ".join(f"{k} {n}" for k, n in counts.items()))
    return flags


def _score_summary(sc: Score, costs: CostTerms, steps_chain_up: int) -> dict[str, Any]:
    """The evaluator's scalars of one link mode (JSON-ready, :attr:`Plan.score_itm`)."""
    d = sc.to_dict()
    keep = ("n_steps", "horizon_steps", "complete", "violation_counts", "min_clearance_m", "n_itm_warnings",
            "min_margin_db", "penalty_total", "terminated_at", "n_speed_infeasible", "gravity_sign")
    return {"J": costs.total, "costs": costs.as_dict(), "steps_chain_up": steps_chain_up, **{k: d[k] for k in keep}}


def _solver_facts(problem: _Problem, run: _Run, sol: milp_solve.MILPSolution) -> dict[str, Any]:
    """Solver facts of the returned plan and the run's time split (:attr:`Plan.solver`)."""
    s, hist = problem.settings, run.history
    return {
        "solver": s.solver,
        "formulation": s.formulation,
        "status": sol.status,
        "objective": sol.objective,
        "bound": sol.bound,
        "gap": sol.gap,
        "solver_status": sol.solver_status,
        "solve_time_s": float(sol.solve_time_s),
        "solve_time_total_s": float(sum(r.solve_time_s for r in hist)),
        "build_time_total_s": float(sum(r.build_time_s for r in hist)),
        "start_time_total_s": float(sum(r.start_time_s for r in hist)),
        "itm_time_total_s": float(sum(r.itm_time_s for r in hist)),
        "no_chain_check_s": float(run.check_s),
        "n_binaries": int(sol.n_binaries),
        "n_free_binaries": int(sol.n_free_binaries),
        "n_constraints": int(sol.n_constraints),
        "n_variables": int(sol.n_variables),
        "time_limit_s": s.time_limit_s,
        "rel_gap_target": s.rel_gap,
        "settings": s.model_dump(),
        "resolved": problem.resolved,
    }


def _assemble(problem: _Problem, run: _Run, sel: int, total_s: float) -> Plan:
    """The :class:`Plan` of iteration ``sel``."""
    rec, sol, v = run.history[sel], run.solutions[sel], run.verdicts[sel]
    assert sol is not None and v is not None  # _select returns iterations with a plan
    sc = problem.world.scenario
    return Plan(
        scenario_name=sc.name,
        scenario=sc.to_dict(),
        dt_s=float(sc.time.dt_s),
        step_offset=problem.i0,
        positions_m=v.positions,
        velocities_mps=v.velocities,
        b_con=rec.b_con,
        b_chain=rec.b_chain,
        r_con_m=rec.r_con_m,
        r_con_next_m=run.radii.copy(),
        hop_up_itm=v.hop_up,
        margin_db=v.margin_db,
        cost_solver=dict(rec.cost_solver),
        cost_itm=v.cost_itm.as_dict(),
        cost_proxy=v.cost_proxy.as_dict(),
        history=run.history,
        selected_iteration=sel,
        termination=run.termination,
        message=run.message,
        converged=run.termination == "converged",
        flags=_flags(run, sel, v),
        solver=_solver_facts(problem, run, sol),
        score_itm=_score_summary(v.score, v.cost_itm, v.score.steps_chain_up_itm),
        score_proxy=_score_summary(v.score, v.cost_proxy, v.score.steps_chain_up_proxy),
        dynamics_residual_m=v.residual_m,
        v_prev_mps=problem.state.velocities_mps,
        total_time_s=total_s,
    )


# --------------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------------


def _best_start(
    model: MILPModel, inst: MILPInstance, prev: milp_solve.MILPSolution | None, carry_over_s: float = 0.0,
    extra: list[tuple[str, np.ndarray, np.ndarray, bool]] | None = None,
    judge: Callable[[dict[Any, float]], float] | None = None,
) -> tuple[Any, str, str]:
    """The warm start of a solve: the best (lowest J under this model, violating no row) of

    - the previous plan, repaired: its ``b~`` and ``b_chain`` recomputed for the new R (hops now
      outside their radius are marked out, and the chain with them);
    - the previous plan carried over (``carry_over_s > 0``): its motion binaries (speed directions,
      box sides, triangles) fixed, a small MILP re-decides the chain and moves the trajectory
      within that pattern (:func:`baselines.milp.solve.polish_start` with the connectivity
      binaries free), so a chain that a short move restores under the new R is kept;
    - the constructive plan (aimed at the current R);
    - ``extra`` trajectories ``(label, positions (N+1, n_p, 3), velocities (N, n_p, 3), preferred)``:
      the straight-line heuristic's flight with anchors (:func:`_heuristic_starts`). A preferred
      candidate that violates no row is taken before any other (the lowest J among them).

    ``judge`` (with anchors, :func:`_itm_judge`) ranks the candidates by J under ITM instead of the
    MILP's J: the MILP credits every claim, the constructive plan's guesses included, and a start
    whose claims ITM refutes then wins over a plan whose chain ITM verified, sending the next solve
    back to claims that fail (measured on suite case ``k3_s1``; :mod:`baselines.anchors`).

    Returns (start values or None, label, note)."""
    cands: list[tuple[str, Any]] = []
    preferred: set[str] = set()
    notes = []
    if prev is not None:
        try:
            repaired = model.start_values(prev.positions_m, prev.velocities_mps)
            cands.append(("previous plan, repaired for the new R", repaired))
            if carry_over_s > 0:
                res = milp_solve.polish_start(model, repaired, time_limit_s=carry_over_s, free=model.connectivity_binaries())
                if res is not None:
                    cands.append(("previous plan, carried over to the new R", res[0]))
                else:
                    notes.append("carry-over of the previous plan found no solution")
        except Exception as exc:  # noqa: BLE001 - a start only costs speed
            notes.append(f"previous plan unusable as a start ({type(exc).__name__}: {exc})")
    try:
        pos, vel = constructive_start(inst)
        cands.append(("constructive plan", model.start_values(pos, vel)))
    except Exception as exc:  # noqa: BLE001 - a missing heuristic only costs speed
        notes.append(f"no constructive start ({type(exc).__name__}: {exc})")
    for name, pos, vel, pref in extra or []:
        if pref:
            preferred.add(name)
        try:
            cands.append((name, model.start_values(pos, vel)))
        except Exception as exc:  # noqa: BLE001 - a start only costs speed
            notes.append(f"{name} unusable as a start ({type(exc).__name__}: {exc})")
    best = None
    for name, vals in cands:
        try:
            n_bad = len(model.start_violations(vals))
            j = model.objective_of(vals) if judge is None else judge(vals)
        except Exception as exc:  # noqa: BLE001
            notes.append(f"{name} unusable as a start ({type(exc).__name__}: {exc})")
            continue
        key = (n_bad > 0, name not in preferred, j)
        if best is None or key < best[0]:
            best = (key, name, vals, j)
    if best is None:
        return None, "none", "; ".join(notes)
    name, vals, j = best[1], best[2], best[3]
    return vals, f"{name} (J = {j:.1f})", "; ".join(notes)


def _heuristic_starts(problem: _Problem, model: MILPModel, first: bool) -> list[tuple[str, np.ndarray, np.ndarray, bool]]:
    """Warm-start candidates from the straight-line heuristic's flight (:mod:`baselines.anchors`):
    the flight itself, and the flight *polished* once per run (every binary fixed at the flight's
    pattern, its anchored claims included, and the LP over positions and velocities solved: it
    keeps the claims and sheds part of the full-speed transit's drag; :func:`baselines.milp.solve.polish_start`).
    Later solves get the polished trajectory again, repaired for their radii and anchor steps.

    At the ``first`` solve the candidates are *preferred* (:func:`_best_start`): the first solve
    starts from the heuristic's ITM-verified chain rather than from the constructive plan, whose
    claims are guesses at the initial radii (measured on suite case ``k3_s1``: started from the
    constructive plan, the solve's optimum claims the chain on all 50 steps at J = -3717 under the
    radius model, ITM refutes every claim, and the next solve, started from that plan carried over,
    ends without a chain; started from the heuristic, the run converges with 46 verified claims).
    """
    f = problem.flight
    out = [("straight-line heuristic's flight", f.positions_m, f.velocities_mps, first)]
    if problem._flight_polished is None:
        try:
            res = milp_solve.polish_start(model, model.start_values(f.positions_m, f.velocities_mps),
                                          time_limit_s=max(problem.settings.carry_over_s, 1.0))
        except Exception:  # noqa: BLE001 - a start only costs speed
            res = None
        if res is None:
            return out
        object.__setattr__(problem, "_flight_polished", _trajectory_of(model, res[0]))
    assert problem._flight_polished is not None
    pos, vel = problem._flight_polished
    return out + [("straight-line heuristic's flight, polished", pos, vel, first)]


def _itm_judge(problem: _Problem, model: MILPModel, radii: np.ndarray) -> Callable[[dict[Any, float]], float]:
    """J under ITM (the evaluator's, claims judged by ITM) of an assignment of ``model``, flown as
    the environment flies it (:func:`_check`'s integration)."""
    inst = problem.base

    def j_itm(values: dict[Any, float]) -> float:
        pos, vel = _flown(problem, _trajectory_of(model, values)[1])
        sc = score(problem.world, pos, vel, link_model=problem.link, r_con_m=radii, step_offset=problem.i0,
                   v_prev_mps=inst.v_prev_mps)
        return float(sc.J_itm)

    return j_itm


def _trajectory_of(model: MILPModel, values: dict[Any, float]) -> tuple[np.ndarray, np.ndarray]:
    """Positions ``(N+1, n_p, 3)`` and velocities ``(N, n_p, 3)`` of an assignment of ``model``."""
    def val(x: Any) -> float:
        return float(values[x]) if not isinstance(x, (int, float, np.floating)) else float(x)

    P = np.vectorize(val, otypes=[float])(model.p)
    V = np.vectorize(val, otypes=[float])(model.v)
    return P, V


def _spread(a: np.ndarray, k: int) -> np.ndarray:
    """Max over steps ``i - k .. i + k`` (along axis 1)."""
    if k <= 0 or a.shape[1] == 0:
        return a
    out = a.copy()
    for s in range(1, k + 1):
        out[:, s:] = np.maximum(out[:, s:], a[:, :-s])
        out[:, :-s] = np.maximum(out[:, :-s], a[:, s:])
    return out


def _env_velocities(scenario: "Scenario", v: np.ndarray) -> np.ndarray:
    """The solver's velocities ``(T, n_p, 3)`` m/s as the environment applies them
    (:func:`envs.mission.trajectory.flown_velocities`)."""
    return flown_velocities(scenario, v)


def _flown(problem: _Problem, velocities_mps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The solver's velocities ``(T, n_p, 3)`` as the environment flies them, and the positions
    ``(T+1, n_p, 3)`` integrated from them by eq. (2)."""
    vel = _env_velocities(problem.world.scenario, velocities_mps)
    return integrate_positions(problem.base.p0_m, vel, problem.base.dt_s), vel


def _check(problem: _Problem, sol: milp_solve.MILPSolution, radii: np.ndarray) -> _Verdict:
    """Integrate the plan as the environment would, score it with the evaluator (ITM and proxy).

    The window of mission steps ``i0+1 .. i0+T`` is scored with its radii ``(n_hops, T)``; the
    step from ``v_prev`` is charged in J_acc, as the MILP (deviation 9) and the environment do,
    and the gravity (12) of a window that ends before the mission's end charges its last move in
    the MILP, the environment and the evaluator alike.
    """
    inst = problem.base
    pos, vel = _flown(problem, np.asarray(sol.velocities_mps, dtype=np.float64))
    resid = float(np.max(np.abs(pos - np.asarray(sol.positions_m))))
    sc = score(problem.world, pos, vel, link_model=problem.link, r_con_m=radii, step_offset=problem.i0,
               v_prev_mps=inst.v_prev_mps)
    return _Verdict(
        positions=pos,
        velocities=vel,
        residual_m=resid,
        hop_up=np.asarray(sc.hop_up_itm, dtype=bool).T.copy(),
        margin_db=np.asarray(sc.margin_db, dtype=np.float64).T.copy(),
        hop_norm_m=np.asarray(sc.proxy_norm_m, dtype=np.float64).T.copy(),
        chain_itm=np.asarray(sc.chain_up_itm, dtype=bool).copy(),
        score=sc,
        loss_db=np.asarray(sc.loss_db, dtype=np.float64).T.copy(),
    )
