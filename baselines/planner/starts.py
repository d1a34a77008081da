"""The warm starts of a solve: the previous plan repaired or carried over to the new radii, the
constructive plan, and (with anchors) the relay heuristic's flight (placement or straight line); ranked by J under the
MILP or, with anchors, under ITM."""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

import baselines.milp.solve as milp_solve
from baselines.milp.constructive import constructive_start
from baselines.milp.instance import MILPInstance
from baselines.milp.model import MILPModel
from envs.mission.evaluate import score

from .settings import Limits
from .state import Problem
from .verdict import flown

__all__ = ["best_start", "carry_over", "heuristic_starts", "itm_judge", "trajectory_of"]


def best_start(
    model: MILPModel, inst: MILPInstance, prev: milp_solve.MILPSolution | None, limits: Limits | None = None,
    extra: list[tuple[str, np.ndarray, np.ndarray, bool]] | None = None,
    judge: Callable[[dict[Any, float]], float] | None = None,
) -> tuple[Any, str, str]:
    """The warm start of a solve: the best (lowest J under this model, violating no row) of

    - the previous plan, repaired: its ``b~`` and ``b_chain`` recomputed for the new R (hops now
      outside their radius are marked out, and the chain with them);
    - the previous plan carried over (``limits.carry_over_s > 0``; None: no carry-over): its motion
      binaries (speed directions, box sides, triangles) fixed, a small MILP re-decides the chain and
      moves the trajectory within that pattern (:func:`carry_over`), so a chain that a short move
      restores under the new R is kept; the solve's :class:`~baselines.planner.settings.Limits` say
      how long it runs (``carry_over_s`` and ``carry_over_nodes``), how often it is repeated from its
      own plan (``carry_over_passes``) and whether HiGHS runs its RINS and RENS heuristics in it
      (``carry_over_sub_mips``);
    - the constructive plan (aimed at the current R);
    - ``extra`` trajectories ``(label, positions (N+1, n_p, 3), velocities (N, n_p, 3), preferred)``:
      the relay heuristic's flight with anchors (:func:`heuristic_starts`). A preferred
      candidate that violates no row is taken before any other (the lowest J among them).

    ``judge`` (with anchors, :func:`itm_judge`) ranks the candidates by J under ITM instead of the
    MILP's J: the MILP credits every claim, the constructive plan's guesses included, and a start
    whose claims ITM refutes then wins over a plan whose chain ITM verified, sending the next solve
    back to claims that fail (:mod:`baselines.anchors`).

    Returns (start values or None, label, note)."""
    cands: list[tuple[str, Any]] = []
    preferred: set[str] = set()
    notes = []
    if prev is not None:
        try:
            repaired = model.start_values(prev.positions_m, prev.velocities_mps)
            cands.append(("previous plan, repaired for the new R", repaired))
            if limits is not None and limits.carry_over_s > 0:
                res, passes = carry_over(model, repaired, limits.carry_over_s, limits.carry_over_nodes,
                                         limits.carry_over_passes, sub_mips=limits.carry_over_sub_mips)
                if res is not None:
                    label = "previous plan, carried over to the new R" + (f" ({passes} passes)" if passes > 1 else "")
                    cands.append((label, res[0]))
                else:
                    notes.append("carry-over of the previous plan found no solution")
        except Exception as exc:  # noqa: BLE001 - a start only costs speed
            notes.append(f"previous plan unusable as a start ({type(exc).__name__}: {exc})")
    try:
        pos, vel = constructive_start(inst, model=model)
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


def carry_over(
    model: MILPModel, start: dict[Any, float], time_limit_s: float, max_nodes: int | None = None, passes: int = 1,
    *, sub_mips: bool = True,
) -> tuple[tuple[dict[Any, float], float] | None, int]:
    """The carry-over of ``start``: :func:`baselines.milp.solve.polish_start` with the connectivity
    binaries free, run again from its own plan while J improves by at least 0.01 % (each pass reads
    the motion binaries anew from the plan's trajectory, :meth:`MILPModel.start_values`, so the
    neighbourhood moves with the plan), at most ``passes`` times; ``sub_mips=False``: without HiGHS's
    RINS and RENS heuristics. Returns ``((values, J) or None, passes run)``."""
    free = model.connectivity_binaries()
    res = milp_solve.polish_start(model, start, time_limit_s=time_limit_s, free=free, max_nodes=max_nodes,
                                  sub_mips=sub_mips)
    done = 1
    while res is not None and done < passes:
        again = milp_solve.polish_start(model, model.start_values(*trajectory_of(model, res[0])),
                                        time_limit_s=time_limit_s, free=free, max_nodes=max_nodes, sub_mips=sub_mips)
        done += 1
        if again is None or again[1] > res[1] - 1e-4 * max(1.0, abs(res[1])):
            break
        res = again
    return res, done


def heuristic_starts(problem: Problem, model: MILPModel, first: bool) -> list[tuple[str, np.ndarray, np.ndarray, bool]]:
    """Warm-start candidates from the relay heuristic's flight (:mod:`baselines.anchors`):
    the flight itself, and the flight *polished* once per run (every binary fixed at the flight's
    pattern, its anchored claims included, and the LP over positions and velocities solved: it
    keeps the claims and sheds part of the full-speed transit's drag; :func:`baselines.milp.solve.polish_start`).
    Later solves get the polished trajectory again, repaired for their radii and anchor steps.

    At the ``first`` solve the candidates are *preferred* (:func:`best_start`): the first solve
    starts from the heuristic's ITM-verified chain rather than from the constructive plan, whose
    claims are guesses at the initial radii: an optimum that claims the chain where ITM refutes it
    sends the next solve, started from that plan carried over, to a plan without a chain.
    """
    f = problem.flight
    out = [(f"{f.label}'s flight", f.positions_m, f.velocities_mps, first)]
    if problem.polished_flight is None:
        try:
            res = milp_solve.polish_start(model, model.start_values(f.positions_m, f.velocities_mps),
                                          time_limit_s=max(problem.settings.carry_over_s, 1.0))
        except Exception:  # noqa: BLE001 - a start only costs speed
            res = None
        if res is None:
            return out
        object.__setattr__(problem, "polished_flight", trajectory_of(model, res[0]))
    assert problem.polished_flight is not None
    pos, vel = problem.polished_flight
    return out + [(f"{f.label}'s flight, polished", pos, vel, first)]


def itm_judge(problem: Problem, model: MILPModel, radii: np.ndarray) -> Callable[[dict[Any, float]], float]:
    """J under ITM (the evaluator's, claims judged by ITM) of an assignment of ``model``, flown as
    the environment flies it (:func:`check`'s integration)."""
    inst = problem.base

    def j_itm(values: dict[Any, float]) -> float:
        pos, vel = flown(problem, trajectory_of(model, values)[1])
        sc = score(problem.world, pos, vel, link_model=problem.link, r_con_m=radii, step_offset=problem.i0,
                   v_prev_mps=inst.v_prev_mps)
        return float(sc.J_itm)

    return j_itm


def trajectory_of(model: MILPModel, values: dict[Any, float]) -> tuple[np.ndarray, np.ndarray]:
    """Positions ``(N+1, n_p, 3)`` and velocities ``(N, n_p, 3)`` of an assignment of ``model``."""
    def val(x: Any) -> float:
        return float(values[x]) if not isinstance(x, (int, float, np.floating)) else float(x)

    P = np.vectorize(val, otypes=[float])(model.p)
    V = np.vectorize(val, otypes=[float])(model.v)
    return P, V
