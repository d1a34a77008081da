"""One iteration of Algorithm 3: solve the MILP (IV-B; the bound (46), the model, its warm start,
the retry without (46)), verify the plan under ITM (IV-C), and update the link floors and the
radii (IV-D; fast-forward and the radius rule)."""

from __future__ import annotations

import dataclasses
import time

import numpy as np

import baselines.milp.solve as milp_solve
from baselines.anchors import refuted_anchor_steps
from baselines.link_floors import hop_distances_m, obstructed, raise_floors
from baselines.milp.instance import MILPInstance
from baselines.milp.model import MILPModel, build_model
from baselines.plan import IterationRecord
from envs.core.chain import directed_hops

from .radius_rules import adaptive_rule, fast_forward_steps, fixed_rule
from .reach import straight_line_chain_steps
from .settings import Limits, PlannerSettings
from .starts import best_start, heuristic_starts, itm_judge
from .state import Problem, Run, Solved, Verdict
from .verdict import check

__all__ = ["solve_with_retry", "record", "verify", "refute_anchors", "convergence", "update_floors",
           "update_radii", "radius_floor"]


def _chain_bound(problem: Problem, prev: milp_solve.MILPSolution | None) -> float | None:
    """The bound (46) after a first plan: J_chain of the previous plan + gamma eps_chain (None: off,
    or no previous plan)."""
    eps = problem.resolved["epsilon_chain"]
    if eps is None or prev is None or prev.cost_terms is None:
        return None
    return float(prev.cost_terms.chain) + float(problem.world.scenario.milp.gamma_chain) * int(eps)


def solve_with_retry(
    problem: Problem, radii: np.ndarray, floors: np.ndarray, anchor_ok: np.ndarray | None,
    prev: milp_solve.MILPSolution | None, limits: Limits | None = None,
) -> Solved:
    """Solve under the bound (46) if in force; if that finds no plan, once more without it.
    ``limits``: the solve's time limit, its carry-over's limits and its stall stop
    (:meth:`PlannerSettings.limits`; None: ``time_limit_s``, ``carry_over_s``, no stall stop)."""
    s = problem.settings
    lim = limits if limits is not None else Limits(s.time_limit_s, s.carry_over_s, None)
    j_bound = _chain_bound(problem, prev)
    first = _solve_once(problem, radii, floors, anchor_ok, j_bound, prev, lim)
    if first.solution.has_solution or j_bound is None or not problem.settings.retry_without_chain_bound:
        return first
    again = _solve_once(problem, radii, floors, anchor_ok, None, prev, lim)
    note = f"with (46) J_chain <= {j_bound:g}: {first.solution.status}; retried without (46)"
    return Solved(again.solution, again.warm_start, first.build_s + again.build_s, first.start_s + again.start_s,
                  note + (f"; {again.note}" if again.note else ""), None, lim[0],
                  first.start_solver_s + again.start_solver_s)


def _build(problem: Problem, inst: MILPInstance) -> MILPModel:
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
    problem: Problem, radii: np.ndarray, floors: np.ndarray, anchor_ok: np.ndarray | None, j_bound: float | None,
    prev: milp_solve.MILPSolution | None, limits: Limits,
) -> Solved:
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
    polish0 = model.polish_solver_s
    warm, label, note = None, "none", ""
    if s.warm_start:
        use_flight = anchored and s.anchors.warm_start and problem.i0 == 0
        extra = heuristic_starts(problem, model, first=prev is None) if use_flight else []
        judge = itm_judge(problem, model, radii) if anchored else None
        warm, label, note = best_start(model, inst, prev, limits, extra, judge)
    t2 = time.perf_counter()
    options = dataclasses.replace(problem.options, time_limit_s=limits.time_limit_s, stall_s=limits.stall_s)
    sol = milp_solve.solve(model, options, warm_start=warm)
    if sol.warm_start and sol.warm_start_violations:
        label += f", {sol.warm_start_violations} violated rows"
    if not sol.has_solution and warm is not None and sol.status == "error" and "warm start" in sol.message:
        # a start the solver interface rejects: solve cold rather than fail
        note = (note + "; " if note else "") + sol.message + "; solved without a warm start"
        sol = milp_solve.solve(model, options, warm_start=None)
        label = "none"
    return Solved(sol, label, t2 - t0, t2 - t1, note, j_bound, limits.time_limit_s, model.polish_solver_s - polish0)


def record(k: int, radii: np.ndarray, floors: np.ndarray, solved: Solved, s: PlannerSettings) -> IterationRecord:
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
        time_limit_s=solved.time_limit_s,
        rel_gap_target=s.rel_gap,
        build_time_s=solved.build_s,
        start_time_s=solved.start_s,
        start_solver_s=solved.start_solver_s,
        solve_time_s=float(sol.solve_time_s),
        solver_own_s=sol.solver_own_s,
        first_incumbent_s=sol.first_incumbent_s,
        incumbent_s=sol.incumbent_s,
        warm_start_accepted=sol.warm_start_accepted if sol.warm_start else None,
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


def verify(problem: Problem, rec: IterationRecord, sol: milp_solve.MILPSolution, radii: np.ndarray) -> Verdict:
    """The ITM check of every directed hop at every step (IV-C), written into ``rec``."""
    t0 = time.perf_counter()
    v = check(problem, sol, radii)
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


def refute_anchors(run: Run, rec: IterationRecord, sol: milp_solve.MILPSolution) -> np.ndarray | None:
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


def convergence(problem: Problem, rec: IterationRecord, no_chain_reason: str) -> tuple[str, str]:
    """Termination and message of a loop in which no claimed hop fails: ``converged``; or, when the
    plan claims no chain step at all (nothing claimed, nothing failed), ``no_chain`` when no chain
    can be had (the no-chain check, or a whole mission on which the placement search
    (:func:`envs.mission.placement.relay_placement`) finds none) and ``chainless`` when the placement
    search finds one."""
    k = rec.index
    if rec.claimed_chain_steps > 0:
        return "converged", (
            f"converged after {k + 1} iteration(s): every hop of the {rec.claimed_chain_steps} step(s) "
            f"with a claimed chain meets its ITM budget"
        )
    line = straight_line_chain_steps(problem)
    why = no_chain_reason or "the MILP claims a chain at no step at these radii"
    tail = (f"the plan's chain is up under ITM at {rec.itm_chain_steps} of {problem.n_steps} steps, the relay "
            f"heuristic's at {line}")
    if problem.i0 == 0 and not no_chain_reason:
        pl = problem.world.placement
        if pl.found:
            # a chain can be held: a plan without one is not the answer "no chain"
            return "chainless", (f"no chain claimed after {k + 1} iteration(s) although the placement search "
                                 f"found one held from step {pl.hold_step}: {why}; {tail}")
        why += f"; the placement search found no placement ({pl.links_evaluated} ITM links)"
    return "no_chain", f"no chain after {k + 1} iteration(s): {why}; {tail}"


def update_floors(problem: Problem, floors: np.ndarray, rec: IterationRecord, v: Verdict) -> tuple[np.ndarray, np.ndarray]:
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


def update_radii(
    problem: Problem, radii: np.ndarray, rec: IterationRecord, failing: np.ndarray, v: Verdict, known_good: np.ndarray,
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


def radius_floor(problem: Problem, r_new: np.ndarray, radii: np.ndarray, rec: IterationRecord, k: int) -> str:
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
