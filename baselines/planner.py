"""Algorithm 3 of the paper: the iterative MILP + ITM path planner, and a receding-horizon replanner.

The loop (:func:`plan`), one MILP solve per iteration::

    R <- R_init everywhere                                         (section V-C: 4500 m)
    preprocess (Algorithms 1, 2 as configured)                     (IV-A)
    repeat
        solve the MILP with radii R (and from the 2nd iteration the bound (46) if configured),
            warm-started from the previous plan (the first from the constructive plan)   (IV-B)
        evaluate every directed hop of the plan at steps 1..N with ITM over the terrain   (IV-C)
        failing = hops the MILP claims (b~_pqi = 1, or the chain claimed at i) with L_pqi > L_max_pqi
        if no hop fails at a step where the chain is claimed: converged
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
  the MILP keeps the freedom to move the hop elsewhere (measured on the paper scenario: cutting
  those straight below ``d`` gave fewer iterations but a much worse plan). So the adaptive radius is
  never above the fixed rule's at a failing pair.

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
  iteration with the lowest ``J`` under ITM (ties: the latest), flagged ``not converged``. A
  converged run returns its last iteration.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from envs.core.chain import directed_hops, n_directed_hops
from envs.core.fileio import read_yaml, validation_message
from envs.core.polyhedral import direction_set
from envs.mission.trajectory import flown_velocities
from envs.mission.world import World, as_world

from .plan import IterationRecord, Plan
from .scenario_instance import StartState, instance_from_scenario, radius_window

if TYPE_CHECKING:  # pragma: no cover
    from baselines.milp.diagnose import Diagnosis
    from envs.scenario.model import Scenario

__all__ = [
    "PlannerError",
    "PlannerConfigError",
    "NoPlanError",
    "AdaptiveSettings",
    "PlannerSettings",
    "load_planner_settings",
    "default_planner_settings_path",
    "plan",
    "replan",
    "fixed_rule",
    "adaptive_rule",
    "fast_forward_steps",
    "TERMINATIONS",
]

TERMINATIONS = ("converged", "radius_exhausted", "iteration_cap", "time_budget", "solver_failure", "interrupted")
"""Reason codes of :attr:`Plan.termination`."""


class PlannerError(RuntimeError):
    """Base class of the planner's errors."""


class PlannerConfigError(ValueError):
    """Invalid planner settings; the message names the field and the reason."""


class NoPlanError(PlannerError):
    """The solver produced no plan at all (first iteration failed). ``history`` holds the records;
    ``diagnosis`` says why, when the first solve was infeasible (None otherwise)."""

    def __init__(self, message: str, history: list[IterationRecord], diagnosis: "Diagnosis | None" = None):
        super().__init__(message)
        self.history = history
        self.diagnosis = diagnosis


# --------------------------------------------------------------------------------------------
# Settings
# --------------------------------------------------------------------------------------------


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)


class AdaptiveSettings(_Model):
    """Parameters of the ``adaptive`` radius rule (see the module docstring).

    Attributes:
        margin_db: aim this far below the budget (dB) when converting the excess loss to a distance.
        loss_slope_db_per_decade: how fast the loss is assumed to fall with distance: 20 is free
            space (the largest shrink; diffraction over terrain falls faster, i.e. needs less).
        max_shrink_fraction: never shrink below ``(1 - f) d`` in one update.
        min_step_m: the fixed part of the cut (every failing radius drops at least this); None: ``r_con``.
        neighbour_steps: known-good distances of this hop at steps ``i +- k`` count too.
    """

    margin_db: float = Field(0.1, ge=0.0, le=20.0)
    loss_slope_db_per_decade: float = Field(20.0, ge=10.0, le=80.0)
    max_shrink_fraction: float = Field(0.1, gt=0.0, lt=1.0)
    min_step_m: float | None = Field(None, gt=0.0)
    neighbour_steps: int = Field(3, ge=0, le=20)


class PlannerSettings(_Model):
    """Settings of the iterative planner (``configs/planner.yaml``).

    Attributes:
        solver: MILP solver (SCIP is far ahead at finding plans here, see the MILP notes).
        formulation: ``compact`` (same optimum, fewer binaries) or ``paper``.
        time_limit_s: wall-clock limit of each MILP solve.
        rel_gap: relative gap at which a solve may stop (reported as optimal).
        threads: solver threads (PuLP's SCIP interface is single-threaded).
        seed: solver random seed.
        msg: show the solver log.
        max_iterations: cap on MILP solves.
        total_time_limit_s: stop before starting a solve once this much wall time has passed.
        rule: radius update rule, ``fixed`` (paper IV-D) or ``adaptive``.
        r_con_init_m: initial radius; None: the scenario's ``milp.r_con_init_m``.
        r_con_step_m: the fixed rule's ``r_con``; None: the scenario's ``milp.r_con_step_m``.
        min_radius_m: stop ("radius exhausted") when an update takes some ``R_pqi`` to or below it.
        radius_margin_m: the solver gets ``R - radius_margin_m`` (see the module docstring).
        epsilon_chain: the bound (46) from the second iteration on: an integer, None (off), or
            ``"scenario"`` (the scenario's ``milp.epsilon_chain``, itself None = off by default).
        retry_without_chain_bound: on an infeasible / empty solve under (46), retry once without it.
        preprocess_comm, preprocess_tin: Algorithms 1 and 2.
        warm_start: start each solve from the previous plan (the first from the constructive plan).
        fast_forward: apply the radius rule ``k`` times at once when the ``k - 1`` solves in between
            could not change the plan (:func:`fast_forward_steps`); the record says ``k``.
        carry_over_s: time limit (s) of the neighbourhood solve that carries the previous plan over
            to the new radii (its motion binaries fixed, the chain re-decided; see the module
            docstring); 0 turns it off. Counted in the iteration's build time.
        adaptive: parameters of the adaptive rule.
    """

    solver: Literal["SCIP", "HIGHS", "CBC"] = "SCIP"
    formulation: Literal["compact", "paper"] = "compact"
    time_limit_s: float = Field(60.0, gt=0.0)
    rel_gap: float = Field(1e-3, ge=0.0, le=1.0)
    threads: int = Field(1, ge=1, le=256)
    seed: int | None = 0
    msg: bool = False
    max_iterations: int = Field(20, ge=1, le=10000)
    total_time_limit_s: float | None = Field(None, gt=0.0)
    rule: Literal["fixed", "adaptive"] = "adaptive"
    r_con_init_m: float | None = Field(None, gt=0.0)
    r_con_step_m: float | None = Field(None, gt=0.0)
    min_radius_m: float = Field(0.0, ge=0.0)
    radius_margin_m: float = Field(0.01, ge=0.0, le=10.0)
    epsilon_chain: int | None | Literal["scenario"] = "scenario"
    retry_without_chain_bound: bool = True
    preprocess_comm: bool = False
    preprocess_tin: bool = True
    warm_start: bool = True
    fast_forward: bool = True
    carry_over_s: float = Field(10.0, ge=0.0)
    adaptive: AdaptiveSettings = AdaptiveSettings()

    @model_validator(mode="after")
    def _check(self) -> "PlannerSettings":
        if isinstance(self.epsilon_chain, int) and not isinstance(self.epsilon_chain, bool) and self.epsilon_chain < 0:
            raise ValueError(f"epsilon_chain must be a non-negative integer, None or 'scenario', got {self.epsilon_chain}")
        return self

    def with_overrides(self, **changes: Any) -> "PlannerSettings":
        """A validated copy with some fields changed (None values are ignored)."""
        data = self.model_dump()
        for k, v in changes.items():
            if v is None:
                continue
            if k not in data:
                raise PlannerConfigError(f"unknown planner setting {k!r}")
            data[k] = v
        return settings_from_dict(data)

    def resolved(self, scenario: "Scenario") -> dict[str, Any]:
        """The values in force for a scenario (scenario defaults filled in)."""
        d = self.model_dump()
        m = scenario.milp
        d["r_con_init_m"] = float(self.r_con_init_m if self.r_con_init_m is not None else m.r_con_init_m)
        d["r_con_step_m"] = float(self.r_con_step_m if self.r_con_step_m is not None else m.r_con_step_m)
        d["epsilon_chain"] = m.epsilon_chain if self.epsilon_chain == "scenario" else self.epsilon_chain
        return d


def settings_from_dict(data: Any, *, source: str = "planner settings") -> PlannerSettings:
    """Validate plain data into :class:`PlannerSettings` (errors name every bad field)."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise PlannerConfigError(f"{source}: expected a mapping, got {type(data).__name__}")
    try:
        return PlannerSettings.model_validate(data)
    except ValidationError as exc:
        raise PlannerConfigError(validation_message(exc, title=f"{source}: invalid planner settings", root="(settings)")) from None


def default_planner_settings_path() -> Path:
    """``configs/planner.yaml`` of the repository."""
    return Path(__file__).resolve().parent.parent / "configs" / "planner.yaml"


def load_planner_settings(path: str | Path | None = None) -> PlannerSettings:
    """Load planner settings from YAML (default ``configs/planner.yaml``; built-in defaults if absent).

    The file holds the settings at top level or under a ``planner:`` key.

    Raises:
        PlannerConfigError: unreadable or malformed YAML, unknown keys, values out of range.
    """
    if path is None:
        p = default_planner_settings_path()
        if not p.is_file():
            return PlannerSettings()
    else:
        p = Path(path)
    data = read_yaml(p, what="planner settings", error=PlannerConfigError)
    if isinstance(data, dict) and set(data) == {"planner"}:
        data = data["planner"]
    return settings_from_dict(data, source=str(p))


# --------------------------------------------------------------------------------------------
# Radius rules (pure functions of the arrays, for testing)
# --------------------------------------------------------------------------------------------


def fixed_rule(r_con_m: np.ndarray, failing: np.ndarray, step_m: float) -> np.ndarray:
    """Section IV-D: ``R_pqi <- max(R_pqi - r_con, 0)`` at the failing ``(hop, step)`` pairs."""
    out = np.array(r_con_m, dtype=np.float64, copy=True)
    out[failing] = np.maximum(out[failing] - step_m, 0.0)
    return out


def fast_forward_steps(
    r_con_m: np.ndarray, failing: np.ndarray, hop_norm_m: np.ndarray, step_m: float, margin_m: float = 0.0
) -> int:
    """How many applications ``k >= 1`` of the fixed rule can be made at once without skipping a
    solve that could change the plan.

    The plan stays feasible under the next radii as long as every failing pair's planned hop length
    ``d`` (polyhedral norm, metres) is still inside its shrunken radius: ``d <= R - j r_con -
    margin``. Only the failing pairs shrink, so the feasible set shrinks while the previous plan
    stays in it: an optimal plan stays optimal (and the (46) bound, computed from the same plan, is
    the same), its ITM check is the same, and the next ``k - 1`` iterations of the paper's rule
    would repeat it. ``k`` is the first ``j`` at which some failing pair's radius drops below its
    planned length: ``k = min over failing pairs of floor((R - margin - d) / r_con) + 1``. All
    arrays ``(n_hops, N)``; ``step_m = r_con > 0``.
    """
    if step_m <= 0:
        raise ValueError(f"step_m must be > 0, got {step_m}")
    if not np.any(failing):
        return 1
    slack = np.asarray(r_con_m, dtype=np.float64)[failing] - margin_m - np.asarray(hop_norm_m, dtype=np.float64)[failing]
    k = np.floor(np.maximum(slack, 0.0) / step_m).astype(np.int64) + 1
    return int(k.min())


def adaptive_rule(
    r_con_m: np.ndarray,
    failing: np.ndarray,
    hop_norm_m: np.ndarray,
    excess_db: np.ndarray,
    known_good_m: np.ndarray,
    settings: AdaptiveSettings,
    step_m: float,
) -> np.ndarray:
    """The adaptive rule (module docstring) at the failing pairs; all arrays ``(n_hops, N)``.

    Args:
        hop_norm_m: planned polyhedral hop lengths ``d``.
        excess_db: ``L - L_max`` (> 0 where failing).
        known_good_m: largest hop length at which ITM found the hop up at that step (or a
            neighbour) in an earlier iteration, ``-inf`` where none.
    """
    out = np.array(r_con_m, dtype=np.float64, copy=True)
    if not np.any(failing):
        return out
    r = out[failing]
    d = hop_norm_m[failing]
    e = np.maximum(excess_db[failing], 0.0)
    step = step_m if settings.min_step_m is None else settings.min_step_m
    fixed = r - step
    # A hop planned within one step of its radius fails because it is too long: estimate the
    # length at which the excess loss would vanish in free space, at most a fraction below d and
    # not below a length known to work. A hop planned well inside its radius fails where it is
    # (terrain), not because of its length: cut it like the fixed rule, so that the MILP keeps the
    # freedom to move it elsewhere.
    boundary = d >= r - step
    est = d * 10.0 ** (-(e + settings.margin_db) / settings.loss_slope_db_per_decade)
    est = np.maximum(est, d * (1.0 - settings.max_shrink_fraction))
    good = known_good_m[failing]
    est = np.where(np.isfinite(good) & (good < d), np.maximum(est, good), est)
    cand = np.where(boundary, np.minimum(fixed, est), fixed)
    out[failing] = np.maximum(np.minimum(r, cand), 0.0)
    return out


# --------------------------------------------------------------------------------------------
# The loop
# --------------------------------------------------------------------------------------------


@dataclass
class _Verdict:
    """The ITM check of one plan (per-hop arrays ``(n_hops, T)``)."""

    positions: np.ndarray
    velocities: np.ndarray
    residual_m: float
    hop_up: np.ndarray
    margin_db: np.ndarray
    hop_norm_m: np.ndarray
    chain_itm: np.ndarray
    cost_itm: dict[str, float]
    cost_proxy: dict[str, float]
    score_itm: dict[str, Any]
    score_proxy: dict[str, Any]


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
        settings: planner settings (default :class:`PlannerSettings`).
        start_state: None (the mission start) or ``(positions (n_p, 3), previous velocities
            (n_p, 3) or None, step i0)`` for a receding-horizon plan (see :func:`replan`).
        horizon_steps: steps to plan (default: to the mission's end).
        r_con_m: initial radii (scalar, per hop, the window or the whole mission ``(n_hops, N)``);
            default ``settings.r_con_init_m`` / the scenario's.
        link_model: the ITM link model (default ``envs.mission.rules.build_link_model``).
        on_solve_start: called as ``f(iteration, R)`` before each solve (progress display).
        on_iteration: called with each :class:`IterationRecord` once its ITM check is done.
        should_stop: asked before each solve; True ends the loop with termination
            ``interrupted`` (as does a solve that SCIP stopped on Ctrl-C), returning the best plan so far.

    Raises:
        NoPlanError: the first solve gave no plan (status in the message).
        KeyboardInterrupt: interrupted before any plan existed.
        ValueError: a bad start state or radius array.
    """
    from baselines.milp.model import build_model
    from baselines.milp.solve import SolverOptions, solve
    t_start = time.perf_counter()
    world = as_world(scenario)
    scenario = world.scenario
    s = settings if settings is not None else PlannerSettings()
    res = s.resolved(scenario)
    n_p = scenario.n_uavs
    n_h = n_directed_hops(n_p)
    state = (
        StartState(scenario.starts_m, None, 0) if start_state is None else StartState.coerce(start_state, n_p)
    )
    i0 = state.step
    base_inst = instance_from_scenario(world, n_steps=horizon_steps, start_state=state)
    n = base_inst.n_steps
    R = radius_window(r_con_m, n_h, scenario.n_steps, i0, n, res["r_con_init_m"])
    if np.any(R < 0) or not np.all(np.isfinite(R)):
        raise ValueError("r_con_m: radii must be finite and >= 0")
    link = link_model if link_model is not None else world.link_model
    step_m = res["r_con_step_m"]
    eps_chain = res["epsilon_chain"]
    options = SolverOptions(
        solver=s.solver, time_limit_s=s.time_limit_s, rel_gap=s.rel_gap, threads=s.threads, msg=s.msg, seed=s.seed
    )
    con_dirs = direction_set(scenario.milp.d_con)
    hops = directed_hops(n_p)

    history: list[IterationRecord] = []
    solutions: list[Any] = []  # MILPSolution per record (None for failures), for warm starts
    verdicts: list[_Verdict | None] = []
    known_good = np.full((n_h, n), -np.inf)
    termination, message = "iteration_cap", ""
    r_next = R.copy()

    for k in range(s.max_iterations):
        if should_stop is not None and should_stop():
            termination, message = "interrupted", f"interrupted after {k} iteration(s)"
            break
        # ---- time budget ---------------------------------------------------------------
        elapsed = time.perf_counter() - t_start
        if s.total_time_limit_s is not None and k > 0 and elapsed >= s.total_time_limit_s:
            termination = "time_budget"
            message = f"time budget of {s.total_time_limit_s:g} s used up after {k} iterations ({elapsed:.1f} s)"
            break
        if on_solve_start is not None:
            on_solve_start(k, R)

        # ---- (46) from the second iteration on ---------------------------------------------
        j_bound = None
        prev = _last_good(solutions)
        if k > 0 and eps_chain is not None and prev is not None and prev.cost_terms is not None:
            j_bound = float(prev.cost_terms.chain) + float(scenario.milp.gamma_chain) * int(eps_chain)

        # ---- solve ----------------------------------------------------------------------------
        sol, ws_label, build_s, note = _solve_once(
            base_inst, R, s, options, j_bound, prev, k, build_model, solve
        )
        if not sol.has_solution and j_bound is not None and s.retry_without_chain_bound:
            first = f"with (46) J_chain <= {j_bound:g}: {sol.status}"
            sol, ws_label, build_s2, note2 = _solve_once(base_inst, R, s, options, None, prev, k, build_model, solve)
            build_s += build_s2
            note = f"{first}; retried without (46)" + (f"; {note2}" if note2 else "")
            j_bound = None
        if sol.solver_status == "userinterrupt":  # SCIP caught a Ctrl-C itself and cut the solve short
            termination, message = "interrupted", f"interrupted (Ctrl-C) during the solve of iteration {k}"
            break
        rec = IterationRecord(
            index=k,
            r_con_m=R.copy(),
            status=sol.status,
            objective=sol.objective,
            bound=sol.bound,
            gap=sol.gap,
            time_limit_s=s.time_limit_s,
            rel_gap_target=s.rel_gap,
            build_time_s=build_s,
            solve_time_s=float(sol.solve_time_s),
            j_chain_bound=j_bound,
            warm_start=ws_label,
            note="; ".join(x for x in (note, sol.message) if x),
        )
        if not sol.has_solution:
            history.append(rec)
            solutions.append(None)
            verdicts.append(None)
            if on_iteration is not None:
                on_iteration(rec)
            termination = "solver_failure"
            message = f"iteration {k}: the solver returned {sol.status!r}" + (f" ({sol.message})" if sol.message else "")
            break
        rec.cost_solver = sol.cost_terms.as_dict() if sol.cost_terms is not None else {}
        rec.b_con = np.asarray(sol.b_con, dtype=np.int8)
        rec.b_chain = np.asarray(sol.b_chain, dtype=np.int8)

        # ---- ITM check of every directed hop at every step --------------------------------------
        t0 = time.perf_counter()
        v = _check(world, base_inst, sol, R, i0, link, con_dirs)
        rec.itm_time_s = time.perf_counter() - t0
        rec.positions_m, rec.velocities_mps = v.positions, v.velocities
        rec.hop_up_itm, rec.margin_db, rec.hop_norm_m = v.hop_up, v.margin_db, v.hop_norm_m
        rec.j_itm, rec.j_proxy = v.cost_itm["total"], v.cost_proxy["total"]
        claimed_chain = rec.b_chain > 0
        claimed = (rec.b_con > 0) | claimed_chain[None, :]
        failing = claimed & ~v.hop_up
        rec.failing = failing
        rec.n_failing = int(failing.sum())
        rec.n_failing_chain = int(failing[:, claimed_chain].sum())
        rec.claimed_chain_steps = int(claimed_chain.sum())
        rec.itm_chain_steps = int(v.chain_itm.sum())
        rec.verified_chain_steps = int((claimed_chain & v.chain_itm).sum())
        history.append(rec)
        solutions.append(sol)
        verdicts.append(v)
        # hop lengths at which ITM passed (known-good radii for the adaptive rule)
        ok_len = np.where(v.hop_up, v.hop_norm_m, -np.inf)
        known_good = np.maximum(known_good, _spread(ok_len, s.adaptive.neighbour_steps))

        # ---- converged? ----------------------------------------------------------------------
        if rec.n_failing_chain == 0:
            r_next = R.copy()
            if on_iteration is not None:
                on_iteration(rec)
            termination = "converged"
            message = (
                f"converged after {k + 1} iteration(s): every hop of the {rec.claimed_chain_steps} step(s) "
                f"with a claimed chain meets its ITM budget"
            )
            break

        # ---- change constraints (IV-D) ------------------------------------------------------------
        k_ff = fast_forward_steps(R, failing, v.hop_norm_m, step_m, s.radius_margin_m) if s.fast_forward else 1
        rec.rule_steps = k_ff
        if s.rule == "fixed" or k_ff > 1:
            # k_ff > 1: every failing hop lies inside R - r_con, where the adaptive rule cuts r_con too
            r_new = fixed_rule(R, failing, k_ff * step_m)
        else:
            r_new = adaptive_rule(R, failing, v.hop_norm_m, -v.margin_db, known_good, s.adaptive, step_m)
        changed = r_new < R
        rec.n_r_changed = int(changed.sum())
        rec.r_shrink_max_m = float(np.max(R - r_new)) if rec.n_r_changed else 0.0
        r_next = r_new
        if on_iteration is not None:
            on_iteration(rec)
        floor = r_new <= s.min_radius_m
        if np.any(floor & changed):
            h, i = np.argwhere(floor & changed)[0]
            p_, q_ = hops[h]
            termination = "radius_exhausted"
            message = (
                f"radius exhausted after {k + 1} iteration(s): R[{p_}->{q_}, step {i + 1 + i0}] = "
                f"{r_new[h, i]:.1f} m <= min radius {s.min_radius_m:g} m; {rec.n_failing_chain} claimed hop(s) still fail ITM"
            )
            break
        R = r_new
    else:
        termination = "iteration_cap"
        last = history[-1] if history else None
        message = (
            f"iteration cap of {s.max_iterations} reached; "
            f"{last.n_failing_chain if last else '?'} claimed hop(s) still fail ITM"
        )

    # ---- choose the plan ----------------------------------------------------------------------
    good = [j for j, v in enumerate(verdicts) if v is not None]
    if not good and termination == "interrupted":
        raise KeyboardInterrupt(message)
    if not good:
        from baselines.milp.diagnose import diagnose
        diag = diagnose(base_inst, uav_names=[u.name for u in scenario.uavs]) if history[0].status == "infeasible" else None
        raise NoPlanError(f"no plan: {message}" + (f"; {diag.summary()}" if diag else ""), history, diag)
    if termination == "converged":
        sel = good[-1]
    else:
        sel = min(good, key=lambda j: (history[j].j_itm, -j))
    rec, sol, v = history[sel], solutions[sel], verdicts[sel]
    flags: list[str] = []
    if termination != "converged":
        flags.append(f"not converged ({termination}): plan of iteration {sel}, the lowest J under ITM")
    if termination == "solver_failure":
        flags.append(f"solver failure: {message}")
    hit = [r.index for r in history if r.status == "feasible"]
    if hit:
        flags.append(f"time limit hit (status feasible, gap not closed) at iteration(s) {hit}")
    if rec.n_failing_chain:
        flags.append(f"{rec.n_failing_chain} hop(s) at claimed chain steps fail ITM in the returned plan")
    total = time.perf_counter() - t_start
    solver_facts = {
        "solver": s.solver,
        "formulation": s.formulation,
        "status": sol.status,
        "objective": sol.objective,
        "bound": sol.bound,
        "gap": sol.gap,
        "solver_status": sol.solver_status,
        "solve_time_s": float(sol.solve_time_s),
        "solve_time_total_s": float(sum(r.solve_time_s for r in history)),
        "build_time_total_s": float(sum(r.build_time_s for r in history)),
        "itm_time_total_s": float(sum(r.itm_time_s for r in history)),
        "n_binaries": int(sol.n_binaries),
        "n_free_binaries": int(sol.n_free_binaries),
        "n_constraints": int(sol.n_constraints),
        "n_variables": int(sol.n_variables),
        "time_limit_s": s.time_limit_s,
        "rel_gap_target": s.rel_gap,
        "settings": s.model_dump(),
        "resolved": res,
    }
    return Plan(
        scenario_name=scenario.name,
        scenario=scenario.to_dict(),
        dt_s=float(scenario.time.dt_s),
        step_offset=i0,
        positions_m=v.positions,
        velocities_mps=v.velocities,
        b_con=rec.b_con,
        b_chain=rec.b_chain,
        r_con_m=rec.r_con_m,
        r_con_next_m=r_next,
        hop_up_itm=v.hop_up,
        margin_db=v.margin_db,
        cost_solver=dict(rec.cost_solver),
        cost_itm=v.cost_itm,
        cost_proxy=v.cost_proxy,
        history=history,
        selected_iteration=sel,
        termination=termination,
        message=message,
        converged=termination == "converged",
        flags=flags,
        solver=solver_facts,
        score_itm=v.score_itm,
        score_proxy=v.score_proxy,
        dynamics_residual_m=v.residual_m,
        v_prev_mps=state.velocities_mps,
        total_time_s=total,
    )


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
# Helpers
# --------------------------------------------------------------------------------------------


def _last_good(solutions: list[Any]) -> Any:
    for sol in reversed(solutions):
        if sol is not None:
            return sol
    return None


def _solve_once(base_inst, R, s: PlannerSettings, options, j_bound, prev, k, build_model, solve):
    """Build and solve one MILP; returns (solution, warm-start label, build time, note)."""
    r_solve = np.maximum(R - s.radius_margin_m, 0.0)
    inst = base_inst.replace(r_con_m=r_solve, j_chain_max=j_bound)
    t0 = time.perf_counter()
    model = build_model(
        inst, formulation=s.formulation, preprocess_comm=s.preprocess_comm, preprocess_tin=s.preprocess_tin
    )
    build_s = time.perf_counter() - t0
    warm, label, note = None, "none", ""
    if s.warm_start:
        t1 = time.perf_counter()
        warm, label, note = _best_start(model, inst, prev, s.carry_over_s)
        build_s += time.perf_counter() - t1
    sol = solve(model, options, warm_start=warm)
    if sol.warm_start and sol.warm_start_violations:
        label += f", {sol.warm_start_violations} violated rows"
    if not sol.has_solution and warm is not None and sol.status == "error" and "warm start" in sol.message:
        # a start the solver interface rejects: solve cold rather than fail
        note = (note + "; " if note else "") + sol.message + "; solved without a warm start"
        sol = solve(model, options, warm_start=None)
        label = "none"
    return sol, label, build_s, note


def _constructive(inst) -> tuple[np.ndarray, np.ndarray]:
    """The constructive plan of an instance (recomputed per solve: its relay stops depend on R)."""
    from baselines.milp.constructive import constructive_start

    c = constructive_start(inst)
    pos, vel = (c.positions_m, c.velocities_mps) if hasattr(c, "positions_m") else (c[0], c[1])
    return np.asarray(pos), np.asarray(vel)


def _best_start(model, inst, prev, carry_over_s: float = 0.0) -> tuple[Any, str, str]:
    """The warm start of a solve: the best (lowest J under this model, violating no row) of

    - the previous plan, repaired: its ``b~`` and ``b_chain`` recomputed for the new R (hops now
      outside their radius are marked out, and the chain with them);
    - the previous plan carried over (``carry_over_s > 0``): its motion binaries (speed directions,
      box sides, triangles) fixed, a small MILP re-decides the chain and moves the trajectory
      within that pattern (:func:`baselines.milp.solve.polish_start` with the connectivity
      binaries free), so a chain that a short move restores under the new R is kept;
    - the constructive plan (aimed at the current R).

    Returns (start values or None, label, note)."""
    from baselines.milp.solve import polish_start

    cands: list[tuple[str, Any]] = []
    notes = []
    if prev is not None:
        try:
            repaired = model.start_values(prev.positions_m, prev.velocities_mps)
            cands.append(("previous plan, repaired for the new R", repaired))
            if carry_over_s > 0:
                res = polish_start(model, repaired, time_limit_s=carry_over_s, free=model.connectivity_binaries())
                if res is not None:
                    cands.append(("previous plan, carried over to the new R", res[0]))
                else:
                    notes.append("carry-over of the previous plan found no solution")
        except Exception as exc:  # noqa: BLE001 - a start only costs speed
            notes.append(f"previous plan unusable as a start ({type(exc).__name__}: {exc})")
    try:
        pos, vel = _constructive(inst)
        cands.append(("constructive plan", model.start_values(pos, vel)))
    except Exception as exc:  # noqa: BLE001 - a missing heuristic only costs speed
        notes.append(f"no constructive start ({type(exc).__name__}: {exc})")
    best = None
    for name, vals in cands:
        try:
            n_bad = len(model.start_violations(vals))
            j = model.objective_of(vals)
        except Exception as exc:  # noqa: BLE001
            notes.append(f"{name} unusable as a start ({type(exc).__name__}: {exc})")
            continue
        key = (n_bad > 0, j)
        if best is None or key < best[0]:
            best = (key, name, vals, j)
    if best is None:
        return None, "none", "; ".join(notes)
    (bad, j), name, vals, _ = best
    return vals, f"{name} (J = {j:.1f})", "; ".join(notes)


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
    """The solver's velocities as the environment applies them (:func:`envs.mission.trajectory.flown_velocities`)."""
    return flown_velocities(scenario, v)


def _check(world: World, inst, sol, R, i0, link, con_dirs) -> _Verdict:
    """Integrate the plan as the environment would, evaluate it with ITM and the proxy."""
    from envs.mission.cost import gravity_per_step
    from envs.mission.evaluate import score
    from envs.mission.trajectory import integrate_positions

    scenario = world.scenario
    vel = _env_velocities(scenario, np.asarray(sol.velocities_mps, dtype=np.float64))
    pos = integrate_positions(inst.p0_m, vel, inst.dt_s)
    resid = float(np.max(np.abs(pos - np.asarray(sol.positions_m))))
    t = vel.shape[0]
    # The window of mission steps i0+1..i0+T with its radii R (n_hops, T); the step from v_prev
    # is charged in J_acc, as the MILP (deviation 9) and the environment do.
    sc = score(world, pos, vel, link_model=link, r_con_m=R, step_offset=i0, v_prev_mps=inst.v_prev_mps)
    hop_up = np.asarray(sc.hop_up_itm, dtype=bool).T.copy()
    margin = np.asarray(sc.margin_db, dtype=np.float64).T.copy()
    norms = np.asarray(sc.proxy_norm_m, dtype=np.float64).T.copy()
    c_itm, c_proxy = sc.costs_itm.as_dict(), sc.costs_proxy.as_dict()
    if inst.gravity_sign == "paper" and i0 + t < scenario.n_steps:
        # The MILP's printed (12) on a window that ends before the mission frees the window's last
        # move; the evaluator (like the environment) frees only the mission's move into step N.
        # Report the MILP's J, as the solver sees it.
        grav = float(np.sum(gravity_per_step(pos, inst.g_p, "paper")))
        for c in (c_itm, c_proxy):
            c["gravity"] = grav
            c["total"] = c["drag"] + c["acceleration"] + c["gravity"] + c["chain"]
    d = sc.to_dict()
    keep = ("n_steps", "horizon_steps", "complete", "violation_counts", "min_clearance_m", "n_itm_warnings",
            "min_margin_db", "penalty_total", "terminated_at", "n_speed_infeasible", "gravity_sign")
    common = {k: d[k] for k in keep if k in d}
    s_itm = {"J": c_itm["total"], "costs": c_itm, "steps_chain_up": int(d["steps_chain_up_itm"]), **common}
    s_proxy = {"J": c_proxy["total"], "costs": c_proxy, "steps_chain_up": int(d["steps_chain_up_proxy"]), **common}
    return _Verdict(
        positions=pos,
        velocities=vel,
        residual_m=resid,
        hop_up=hop_up,
        margin_db=margin,
        hop_norm_m=norms,
        chain_itm=np.asarray(sc.chain_up_itm, dtype=bool).copy(),
        cost_itm=c_itm,
        cost_proxy=c_proxy,
        score_itm=s_itm,
        score_proxy=s_proxy,
    )
