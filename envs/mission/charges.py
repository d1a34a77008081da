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
from typing import Mapping

import numpy as np

from envs.mission.cost import CostTerms, GravitySign, acceleration_per_step, step_costs, total_costs
from envs.mission.rules import PENALISED_VIOLATIONS, VIOLATIONS, ScenarioArrays

__all__ = ["StepCharges", "step_charges"]


@dataclass(frozen=True, eq=False)
class StepCharges:
    """The charges of ``T`` consecutive mission steps (row ``k``: mission step ``i0 + k + 1``).

    Attributes:
        costs: ``{"drag", "acceleration", "gravity", "chain"}``, each ``(T,)``, the J terms per step.
        violation_counts: kind -> ``(T,)`` int, the UAVs violating it at each step, for every kind
            of :data:`~envs.mission.rules.VIOLATIONS`.
        penalty_weights: penalised kind -> weight per violating UAV and step.
        ended: ``(T,)`` bool, whether a ``terminate_on`` kind occurs at the step.
        terminate_on: the kinds that end an episode.
        early_end: the early-end charge, ``gamma_chain`` x the steps not flown (0 if none).
    """

    costs: dict[str, np.ndarray]
    violation_counts: dict[str, np.ndarray]
    penalty_weights: dict[str, float]
    ended: np.ndarray
    terminate_on: tuple[str, ...]
    early_end: float

    @property
    def cost_terms(self) -> CostTerms:
        """The J terms summed over the steps."""
        return total_costs(self.costs)

    @property
    def penalties(self) -> dict[str, float]:
        """Weight x count over the steps per penalised kind, then ``"early_end"``."""
        out = {k: self.penalty_weights[k] * int(np.sum(self.violation_counts[k])) for k in PENALISED_VIOLATIONS}
        out["early_end"] = self.early_end
        return out

    @property
    def penalty_total(self) -> float:
        """The sum of :attr:`penalties`."""
        return float(sum(self.penalties.values()))

    @property
    def terminated_at(self) -> int | None:
        """The first step ``k + 1`` (``1..T``) at which a ``terminate_on`` kind occurs, None if none."""
        return int(np.argmax(self.ended)) + 1 if self.ended.any() else None

    @property
    def terminated_by(self) -> tuple[str, ...]:
        """The ``terminate_on`` kinds that occur at :attr:`terminated_at` (empty if none)."""
        k = self.terminated_at
        return () if k is None else tuple(kind for kind in self.terminate_on if self.violation_counts[kind][k - 1])


def step_charges(
    arr: ScenarioArrays,
    positions_m: np.ndarray,
    velocities_mps: np.ndarray,
    chain_up: np.ndarray,
    violations: Mapping[str, np.ndarray],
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
        violations: kind -> ``(T, n_p)`` bool for every kind of
            :data:`~envs.mission.rules.VIOLATIONS` (:func:`envs.mission.rules.chain_rules`).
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
        costs["acceleration"][0] = acceleration_per_step(np.stack((v_prev_mps, velocities_mps[0])), arr.r_acc)[0]
    counts = {k: np.count_nonzero(violations[k], axis=-1) for k in VIOLATIONS}
    stop = arr.terminate_on if terminate_on is None else tuple(terminate_on)
    ended = np.zeros(t, dtype=bool)
    for k in stop:
        ended |= counts[k] > 0
    left = big_n - i0 - t
    # the window ends at its first termination, before the mission's end: charge the steps not flown
    early = arr.early_end_chain and left > 0 and bool(ended[-1]) and not ended[:-1].any()
    return StepCharges(
        costs=costs,
        violation_counts=counts,
        penalty_weights={k: float(w) for k, w in zip(PENALISED_VIOLATIONS, arr.weights)},
        ended=ended,
        terminate_on=stop,
        early_end=arr.gamma_chain * left if early else 0.0,
    )
