"""What the steps of a mission are charged: their share of J (45), the penalties and the early end.

One function for the environment (one step at a time) and the evaluator (every step of a
trajectory at once), so that an episode's rewards add up to ``-(J + penalties)`` of its
trajectory by construction. Step ``i`` of the mission is the move ``p_{i-1} -> p_i``; it carries

* the J terms of :func:`envs.mission.cost.step_costs`: drag of ``v_{i-1}``, the acceleration
  ``v_{i-2} -> v_{i-1}`` (from the previous velocity at a window's first step, none at the
  mission's first), the gravity of the move (under ``gravity_sign = "paper"`` only the mission's
  move into step ``N`` is free: eq. (12) as printed ends at ``z_{N-1}``), and ``gamma_chain`` if
  the chain is down at ``p_i`` (30);
* the penalties: ``scenario.penalties`` weight x the number of UAVs violating each penalised rule
  at ``p_i`` (:data:`envs.mission.rules.PENALISED_VIOLATIONS`);
* the early end: a window that ends at its first ``terminate_on`` violation before the mission's
  step ``N`` is charged ``gamma_chain`` for every step not flown (``penalties.early_end_chain``),
  the chain cost a crashed team would otherwise escape.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from envs.mission.cost import CostTerms, GravitySign, acceleration_per_step, step_costs, total_costs
from envs.mission.rules import PENALISED_VIOLATIONS, VIOLATIONS, ScenarioArrays

__all__ = ["StepCharges", "step_charges"]

_PENALISED_ROWS = tuple(VIOLATIONS.index(k) for k in PENALISED_VIOLATIONS)


@dataclass(eq=False, slots=True)
class StepCharges:
    """The charges of ``T`` consecutive mission steps (row ``k``: mission step ``i0 + k + 1``).

    A plain record (not frozen: the environment builds one every step, and a frozen dataclass
    costs several times as much to build).

    Attributes:
        costs: ``{"drag", "acceleration", "gravity", "chain"}``, each ``(T,)``, the J terms per step.
        cost_terms: the J terms summed over the steps.
        violation_counts: kind -> ``(T,)`` int, the UAVs violating it at each step, for every kind
            of :data:`~envs.mission.rules.VIOLATIONS`.
        penalty_weights: penalised kind -> weight per violating UAV and step.
        penalties: weight x count over the steps per penalised kind, then ``"early_end"``.
        penalty_total: the sum of :attr:`penalties`.
        terminate_on: the kinds that end an episode.
        ended: ``(T,)`` bool, whether a ``terminate_on`` kind occurs at the step.
        terminated_at: the first step ``k + 1`` (``1..T``) at which one occurs, None if none.
        terminated_by: the ``terminate_on`` kinds that occur at :attr:`terminated_at` (empty if none).
        early_end: the early-end charge, ``gamma_chain`` x the steps not flown (0 if none).
    """

    costs: dict[str, np.ndarray]
    cost_terms: CostTerms
    violation_counts: dict[str, np.ndarray]
    penalty_weights: dict[str, float]
    penalties: dict[str, float]
    penalty_total: float
    terminate_on: tuple[str, ...]
    ended: np.ndarray
    terminated_at: int | None
    terminated_by: tuple[str, ...]
    early_end: float


@numba.njit(cache=True)
def _tally(flags, stop_rows, per_step, totals, ended):
    """Counts violating UAVs per kind and step (``flags (K, T, n_p)`` -> ``per_step (K, T)``, their
    sums ``totals (K,)``) and marks the steps where a kind of ``stop_rows`` occurs (``ended (T,)``);
    returns the first such step, or -1."""
    n_k, n_t, n = flags.shape
    for j in range(n_k):
        tot = 0
        for t in range(n_t):
            c = 0
            for k in range(n):
                if flags[j, t, k]:
                    c += 1
            per_step[j, t] = c
            tot += c
        totals[j] = tot
    first = -1
    for t in range(n_t):
        e = False
        for r in stop_rows:
            if per_step[r, t] > 0:
                e = True
        ended[t] = e
        if e and first < 0:
            first = t
    return first


def step_charges(
    arr: ScenarioArrays,
    positions_m: np.ndarray,
    velocities_mps: np.ndarray,
    chain_up: np.ndarray,
    violation_flags: np.ndarray,
    *,
    step_offset: int = 0,
    v_prev_mps: np.ndarray | None = None,
    gravity_sign: GravitySign | None = None,
    terminate_on: tuple[str, ...] | None = None,
) -> StepCharges:
    """The charges of mission steps ``i0 + 1 .. i0 + T`` (see the module docstring).

    Args:
        arr: the scenario's arrays.
        positions_m: ``(T+1, n_p, 3)`` positions ``p_{i0} .. p_{i0+T}``, m.
        velocities_mps: ``(T, n_p, 3)`` velocities ``v_{i0} .. v_{i0+T-1}``, m/s.
        chain_up: ``(T,)`` bool, the chain at ``p_{i0+1} .. p_{i0+T}`` (judged by ITM or the proxy).
        violation_flags: ``(len(VIOLATIONS), T, n_p)`` bool, every kind of
            :data:`~envs.mission.rules.VIOLATIONS` in that order (``violation_flags`` of
            :func:`envs.mission.rules.chain_rules`).
        step_offset: ``i0``, the mission step of ``positions_m[0]``.
        v_prev_mps: ``(n_p, 3)`` the velocity flown into ``p_{i0}``, m/s: its change to ``v_{i0}``
            is charged at the first step; None charges nothing there (the mission's start).
        gravity_sign: ``"climb"`` or ``"paper"``; default the scenario's.
        terminate_on: the kinds that end an episode; default the scenario's.
    """
    t = velocities_mps.shape[0]
    i0 = int(step_offset)
    big_n = arr.n_steps
    costs = step_costs(
        positions_m, velocities_mps, chain_up,
        v_min_mps=arr.v_min, v_cruise_mps=arr.v_cruise, t_p=arr.t_p, r_acc=arr.r_acc, g_p=arr.g_p,
        gamma_chain=arr.gamma_chain, vel_directions=arr.vel_dirs,
        gravity_sign=arr.gravity_sign if gravity_sign is None else gravity_sign,
        gravity_last_move_free=i0 + t >= big_n,
    )
    if v_prev_mps is not None:
        costs["acceleration"][0] = acceleration_per_step(np.array((v_prev_mps, velocities_mps[0])), arr.r_acc)[0]

    stop = arr.terminate_on if terminate_on is None else tuple(terminate_on)
    rows = [VIOLATIONS.index(k) for k in stop]
    per_step = np.empty((len(VIOLATIONS), t), dtype=np.int64)
    totals = np.empty(len(VIOLATIONS), dtype=np.int64)
    ended = np.empty(t, dtype=np.bool_)
    first = _tally(violation_flags, np.array(rows, dtype=np.int64), per_step, totals, ended)
    at = None if first < 0 else first + 1
    by = () if at is None else tuple(k for k, j in zip(stop, rows) if per_step[j, first])
    totals = totals.tolist()
    # the window ends at its first termination, before the mission's end: charge the steps not flown
    left = big_n - i0 - t
    early = arr.gamma_chain * left if (arr.early_end_chain and left > 0 and at == t) else 0.0

    weights = dict(zip(PENALISED_VIOLATIONS, arr.weights.tolist()))
    penalties = {k: weights[k] * totals[j] for k, j in zip(PENALISED_VIOLATIONS, _PENALISED_ROWS)}
    penalties["early_end"] = early
    return StepCharges(
        costs=costs,
        cost_terms=total_costs(costs),
        violation_counts={k: per_step[j] for j, k in enumerate(VIOLATIONS)},
        penalty_weights=weights,
        penalties=penalties,
        penalty_total=float(sum(penalties.values())),
        terminate_on=stop,
        ended=ended,
        terminated_at=at,
        terminated_by=by,
        early_end=early,
    )
