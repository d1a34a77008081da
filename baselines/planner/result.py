"""The result of a run: the iteration whose plan is returned (:func:`select`), its flags and the
:class:`~baselines.plan.Plan` (:func:`assemble`), or the error of a run without any plan."""

from __future__ import annotations

from typing import Any

import numpy as np

import baselines.milp.solve as milp_solve
from baselines.plan import Plan
from envs.mission.cost import CostTerms
from envs.mission.evaluate import Score

from .state import NoPlanError, Problem, Run, Verdict

__all__ = ["select", "assemble", "no_plan"]


def no_plan(run: Run, problem: Problem) -> Exception:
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


def select(run: Run) -> int:
    """The iteration whose plan is returned (at least one iteration has a plan): the last one of a
    converged (or chain-less) run; otherwise the lowest J under ITM (ties: the latest). Plans the
    evaluator finds a violation in are chosen only when no other plan exists."""
    good = [j for j, v in enumerate(run.verdicts) if v is not None]
    if run.termination in ("converged", "no_chain"):
        return good[-1]
    valid = [j for j in good if run.verdicts[j].n_violations == 0] or good  # type: ignore[union-attr]
    return min(valid, key=lambda j: (run.history[j].j_itm, -j))


def _flags(run: Run, sel: int, v: Verdict) -> list[str]:
    """What a user must know about the returned plan."""
    flags: list[str] = []
    if run.termination not in ("converged", "no_chain"):
        flags.append(f"not converged ({run.termination}): plan of iteration {sel}, the lowest J under ITM")
    if run.termination == "no_chain":
        flags.append(f"no chain: {run.message}")
    if run.termination == "solver_failure":
        flags.append(f"solver failure: {run.message}")
    if run.history[sel].status == "heuristic":
        flags.append(f"the relay heuristic's flight is returned: {run.history[sel].note}")
    stalled = [r.index for r in run.history if r.status == "feasible" and "without a new incumbent" in r.note]
    hit = [r.index for r in run.history if r.status == "feasible" and r.index not in stalled]
    if hit:
        flags.append(f"time limit hit (status feasible, gap not closed) at iteration(s) {hit}")
    if stalled:
        flags.append(f"stopped on a stall (no new incumbent; status feasible, gap not closed) at iteration(s) {stalled}")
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


def _solver_facts(problem: Problem, run: Run, sol: milp_solve.MILPSolution) -> dict[str, Any]:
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
        "start_solver_total_s": float(sum(r.start_solver_s for r in hist)),
        "itm_time_total_s": float(sum(r.itm_time_s for r in hist)),
        "solver_own_total_s": (float(sum(r.solver_own_s for r in hist))
                               if hist and all(r.solver_own_s is not None for r in hist) else None),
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


def assemble(problem: Problem, run: Run, sel: int, total_s: float) -> Plan:
    """The :class:`Plan` of iteration ``sel``."""
    rec, sol, v = run.history[sel], run.solutions[sel], run.verdicts[sel]
    assert sol is not None and v is not None  # select returns iterations with a plan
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
