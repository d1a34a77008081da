"""The terms of the paper's objective (45), computed from a trajectory.

Indexing follows the paper: positions ``p_i`` for ``i = 0..N`` and velocities ``v_i`` for
``i = 0..N-1`` with eq. (2), ``p_{i+1} = p_i + dt v_i``.

- drag (3): ``sum_p sum_{i=0}^{N-1} t_p (Vc_p^2 + 2 Vc_p (V_approx_pi - Vc_p))``. ``V_approx`` is the
  value the MILP settles on for given velocities: the drag grows with it, so at an optimum it sits
  on its lower bounds (4) and (20): ``V_approx = max(max_kl v . xi_kl, V_min)``.
- acceleration (9)-(11): ``sum_p sum_{i=0}^{N-2} sum_j r_pj |v_j,p,i+1 - v_j,p,i|``.
- gravity (12): as printed, ``g_p (z_p0 - z_p(N-1))``, rewards ending high; the text says it should
  charge for climbing. ``sign="climb"`` (the default) charges ``g_p (z_pN - z_p0)``;
  ``sign="paper"`` reproduces the printed expression.
- chain (30): ``gamma_chain * sum_{i=1}^{N} (1 - b_chain_i)``.

Per-step shares (:func:`step_costs`) add up exactly to the totals, so the environment's rewards
summed over an episode equal the evaluator's J.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from envs.core.polyhedral import polyhedral_norm

__all__ = [
    "GravitySign",
    "CostTerms",
    "speed_approx",
    "drag_per_step",
    "acceleration_per_step",
    "gravity_per_step",
    "chain_per_step",
    "step_costs",
    "total_costs",
]

GravitySign = Literal["climb", "paper"]


@dataclass(frozen=True)
class CostTerms:
    """The four terms of J (45), each in the objective's (dimensionless) units."""

    drag: float
    acceleration: float
    gravity: float
    chain: float

    @property
    def total(self) -> float:
        """J = J_drag + J_acc + J_gravity + J_chain."""
        return self.drag + self.acceleration + self.gravity + self.chain

    def as_dict(self) -> dict[str, float]:
        return {
            "drag": self.drag,
            "acceleration": self.acceleration,
            "gravity": self.gravity,
            "chain": self.chain,
            "total": self.total,
        }


def speed_approx(velocities_mps: np.ndarray, v_min_mps: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """``V_approx`` of eqs. (4)-(7), (20) at the MILP's optimum for the given velocities.

    Args:
        velocities_mps: ``(N, n_p, 3)`` m/s.
        v_min_mps: ``(n_p,)`` minimum speeds, m/s.
        directions: ``(m, 3)`` unit vectors of eq. (6) for ``D_vel``.

    Returns:
        ``(N, n_p)`` m/s.
    """
    return np.maximum(polyhedral_norm(velocities_mps, directions), np.asarray(v_min_mps)[None, :])


def drag_per_step(v_approx_mps: np.ndarray, v_cruise_mps: np.ndarray, t_p: np.ndarray) -> np.ndarray:
    """Eq. (3) per time step ``i = 0..N-1``, summed over UAVs. Shape ``(N,)``."""
    vc = np.asarray(v_cruise_mps, dtype=np.float64)[None, :]
    per = np.asarray(t_p, dtype=np.float64)[None, :] * (vc**2 + 2.0 * vc * (v_approx_mps - vc))
    return per.sum(axis=1)


def acceleration_per_step(velocities_mps: np.ndarray, r_acc: np.ndarray) -> np.ndarray:
    """Eqs. (9)-(11) per step ``i = 0..N-2`` (change from ``v_i`` to ``v_{i+1}``). Shape ``(N-1,)``.

    Args:
        velocities_mps: ``(N, n_p, 3)``.
        r_acc: ``(n_p, 3)`` non-negative weights.
    """
    v = np.asarray(velocities_mps, dtype=np.float64)
    dv = np.abs(v[1:] - v[:-1])
    return np.einsum("ipj,pj->i", dv, np.asarray(r_acc, dtype=np.float64))


def gravity_per_step(
    positions_m: np.ndarray, g_p: np.ndarray, sign: GravitySign = "climb", *, last_move_free: bool = True
) -> np.ndarray:
    """Eq. (12) split over the moves ``p_i -> p_{i+1}``, ``i = 0..N-1``. Shape ``(N,)``.

    ``climb``: ``g_p (z_{i+1} - z_i)``, which sums to ``g_p (z_N - z_0)``.
    ``paper``: ``-g_p (z_{i+1} - z_i)`` for ``i + 1 <= N - 1`` and 0 for the last move, which sums to
    the printed ``g_p (z_0 - z_{N-1})``. ``last_move_free=False`` charges the last move too: the
    positions are part of a mission that goes on after them (a window, or one environment step
    before the mission's last), whose free move into step N lies elsewhere.
    """
    g = np.asarray(g_p, dtype=np.float64)
    z = np.asarray(positions_m, dtype=np.float64)[:, :, 2]
    dz = (z[1:] - z[:-1]) * g[None, :]
    per = dz.sum(axis=1)
    if sign == "climb":
        return per
    if sign == "paper":
        out = -per
        if last_move_free and out.size:
            out[-1] = 0.0
        return out
    raise ValueError(f"gravity sign must be 'climb' or 'paper', got {sign!r}")


def chain_per_step(chain_up: np.ndarray, gamma_chain: float) -> np.ndarray:
    """Eq. (30) per step ``i = 1..N``: ``gamma_chain`` where the chain is down. Shape ``(N,)``."""
    return gamma_chain * (1.0 - np.asarray(chain_up, dtype=np.float64))


def step_costs(
    positions_m: np.ndarray,
    velocities_mps: np.ndarray,
    chain_up: np.ndarray,
    *,
    v_min_mps: np.ndarray,
    v_cruise_mps: np.ndarray,
    t_p: np.ndarray,
    r_acc: np.ndarray,
    g_p: np.ndarray,
    gamma_chain: float,
    vel_directions: np.ndarray,
    gravity_sign: GravitySign = "climb",
    gravity_last_move_free: bool = True,
) -> dict[str, np.ndarray]:
    """Each term of J as its share of environment step ``i`` (the move ``p_i -> p_{i+1}``).

    Step ``i`` (``0..N-1``) carries drag of ``v_i``, the acceleration ``v_{i-1} -> v_i`` (none at
    ``i = 0``), the gravity of the move, and the chain cost at the arrival ``p_{i+1}``.

    Args:
        positions_m: ``(N+1, n_p, 3)``.
        velocities_mps: ``(N, n_p, 3)``.
        chain_up: ``(N,)`` bool, whether the chain is up at ``p_1..p_N``.

    Returns:
        ``{"drag", "acceleration", "gravity", "chain"}`` each of shape ``(N,)``.
    """
    n = velocities_mps.shape[0]
    v_apx = speed_approx(velocities_mps, v_min_mps, vel_directions)
    acc = np.zeros(n)
    if n > 1:
        acc[1:] = acceleration_per_step(velocities_mps, r_acc)
    return {
        "drag": drag_per_step(v_apx, v_cruise_mps, t_p),
        "acceleration": acc,
        "gravity": gravity_per_step(positions_m, g_p, gravity_sign, last_move_free=gravity_last_move_free),
        "chain": chain_per_step(chain_up, gamma_chain),
    }


def total_costs(per_step: dict[str, np.ndarray]) -> CostTerms:
    """Sum :func:`step_costs` over the episode."""
    add = np.add.reduce  # what np.sum runs, without its dispatch
    return CostTerms(
        drag=float(add(per_step["drag"])),
        acceleration=float(add(per_step["acceleration"])),
        gravity=float(add(per_step["gravity"])),
        chain=float(add(per_step["chain"])),
    )
