"""A relay trajectory: positions and velocities of every UAV, in the paper's indexing.

``positions_m[i]`` is ``p_i`` for ``i = 0..T`` and ``velocities_mps[i]`` is ``v_i`` for
``i = 0..T-1``, linked by eq. (2), ``p_{i+1} = p_i + dt v_i``. ``T`` is the number of steps flown:
the scenario's horizon ``N`` for a full episode or plan, fewer for an episode that terminated early.

The environment (:meth:`envs.relay_env.RelayEnv.trajectory`), the planner and the heuristics all
hand their output to :func:`envs.mission.evaluate.score` in this form.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from envs.core.command import actions_from_velocities, velocities_from_actions
from envs.core.polyhedral import direction_set

if TYPE_CHECKING:  # pragma: no cover
    from envs.scenario.model import Scenario

__all__ = ["Trajectory", "integrate_positions", "flown_velocities"]


def integrate_positions(start_m: np.ndarray, velocities_mps: np.ndarray, dt_s: float) -> np.ndarray:
    """Positions of eq. (2), accumulated in the same order as the environment steps.

    Args:
        start_m: ``(n_p, 3)`` initial positions ``p_0``.
        velocities_mps: ``(T, n_p, 3)`` velocities ``v_0..v_{T-1}``.
        dt_s: sample time.

    Returns:
        ``(T + 1, n_p, 3)``: ``p_0`` and ``p_{i+1} = p_i + dt * v_i`` evaluated step by step (bit for
        bit what :class:`envs.relay_env.RelayEnv` computes).
    """
    p0 = np.asarray(start_m, dtype=np.float64)
    v = np.asarray(velocities_mps, dtype=np.float64)
    if v.ndim != 3 or v.shape[2] != 3 or p0.shape != v.shape[1:]:
        raise ValueError(
            f"start_m must be (n_p, 3) and velocities_mps (T, n_p, 3), got {p0.shape} and {v.shape}"
        )
    out = np.empty((v.shape[0] + 1, *p0.shape))
    out[0] = p0
    dt = float(dt_s)
    for i in range(v.shape[0]):
        out[i + 1] = out[i] + dt * v[i]
    return out


def flown_velocities(scenario: "Scenario", velocities_mps: np.ndarray, *, v_prev_mps: np.ndarray | None = None) -> np.ndarray:
    """The velocities the environment flies when it is commanded ``velocities_mps`` step by step.

    Each ``v_i`` becomes the action :func:`~envs.core.command.actions_from_velocities` and goes
    through the environment's command pipeline (:func:`~envs.core.command.velocities_from_actions`:
    the action box, then the projection onto the scenario's speed set; no acceleration limit).
    A velocity of the speed set comes back unchanged, so this is what a plan's velocities become
    when the plan is replayed, and what the planner checks with ITM.

    Args:
        scenario: the scenario (its UAVs' ``V_min``, ``V_max``, ``alpha_vel`` and ``D_vel``).
        velocities_mps: ``(T, n_p, 3)`` commanded velocities, m/s.
        v_prev_mps: ``(n_p, 3)`` the velocity flown before the first step, m/s (the direction a
            zero command keeps); None: an episode's start.

    Returns:
        ``(T, n_p, 3)`` applied velocities, m/s.
    """
    v_min, v_max = scenario.uav_array("v_min_mps"), scenario.uav_array("v_max_mps")
    actions = actions_from_velocities(velocities_mps, v_max)
    dirs = direction_set(scenario.milp.d_vel)
    return velocities_from_actions(actions, v_min, v_max, scenario.milp.alpha_vel, dirs, v_prev_mps=v_prev_mps)[0]


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Positions ``(T+1, n_p, 3)`` and velocities ``(T, n_p, 3)`` of one episode or plan.

    Arrays are copied and made read-only on construction.
    """

    positions_m: np.ndarray
    velocities_mps: np.ndarray
    dt_s: float

    def __post_init__(self) -> None:
        p = np.array(self.positions_m, dtype=np.float64)
        v = np.array(self.velocities_mps, dtype=np.float64)
        if p.ndim != 3 or p.shape[2] != 3 or v.ndim != 3 or v.shape[2] != 3:
            raise ValueError(f"positions_m must be (T+1, n_p, 3) and velocities_mps (T, n_p, 3), got {p.shape}, {v.shape}")
        if p.shape[0] != v.shape[0] + 1 or p.shape[1] != v.shape[1]:
            raise ValueError(
                f"positions_m {p.shape} and velocities_mps {v.shape} do not match: need T+1 positions for T velocities"
            )
        if not (float(self.dt_s) > 0.0):
            raise ValueError(f"dt_s must be positive, got {self.dt_s}")
        p.flags.writeable = False
        v.flags.writeable = False
        object.__setattr__(self, "positions_m", p)
        object.__setattr__(self, "velocities_mps", v)
        object.__setattr__(self, "dt_s", float(self.dt_s))

    @classmethod
    def from_velocities(cls, start_m: np.ndarray, velocities_mps: np.ndarray, dt_s: float) -> "Trajectory":
        """Integrate eq. (2) from ``p_0`` (see :func:`integrate_positions`)."""
        return cls(integrate_positions(start_m, velocities_mps, dt_s), np.asarray(velocities_mps, dtype=np.float64), dt_s)

    @property
    def n_steps(self) -> int:
        """``T``, the number of steps (velocities)."""
        return int(self.velocities_mps.shape[0])

    @property
    def n_uavs(self) -> int:
        return int(self.velocities_mps.shape[1])

    def dynamics_residual_m(self) -> float:
        """``max |p_{i+1} - p_i - dt v_i|`` over the trajectory (0 for an environment episode)."""
        if self.n_steps == 0:
            return 0.0
        r = self.positions_m[1:] - self.positions_m[:-1] - self.dt_s * self.velocities_mps
        return float(np.max(np.abs(r)))

    def actions(self, v_max_mps: np.ndarray) -> np.ndarray:
        """``(T, n_p, 3)`` float64 environment actions replaying this trajectory
        (:func:`~envs.core.command.actions_from_velocities`; ``v_max_mps``: ``(n_p,)``, m/s).

        Pass them to :meth:`envs.relay_env.RelayEnv.step` as float64 (not float32) arrays to replay
        the velocities to floating-point precision.
        """
        return actions_from_velocities(self.velocities_mps, v_max_mps)

    def save(self, path: str | Path) -> Path:
        """Write an ``.npz`` with ``positions_m``, ``velocities_mps`` and ``dt_s``."""
        path = Path(path)
        np.savez(path, positions_m=self.positions_m, velocities_mps=self.velocities_mps, dt_s=self.dt_s)
        return path if path.suffix == ".npz" else path.with_name(path.name + ".npz")

    @classmethod
    def load(cls, path: str | Path) -> "Trajectory":
        with np.load(Path(path)) as d:
            return cls(d["positions_m"], d["velocities_mps"], float(d["dt_s"]))
