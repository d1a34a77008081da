"""The one adapter from a :class:`envs.scenario.model.Scenario` to the MILP's data (:class:`MILPInstance`).

Everything the MILP needs from a scenario is read here and nowhere else:

- the station antenna positions (ground height under the station + mast,
  :attr:`World.stations_m`), nodes 0 and ``n_p + 1`` of the chain;
- the TIN of constraints (35)-(41) (:attr:`World.tin`);
- Table I values (speeds, weights, boxes, clearance, discretisation levels, gamma_chain);
- the radii ``R_pqi`` (default: ``milp.r_con_init_m`` for every directed hop and step);
- whether the instance ends at the mission's end (only then is the printed gravity (12)'s last
  move free: a window that ends earlier is charged for it, as the environment and the evaluator do);
- for the receding-horizon planner, a start state: the UAV positions and the velocity flown
  just before (for the acceleration term's continuity), at mission step ``i0``.

Index conventions follow :mod:`baselines.milp.instance`: ``r_con_m`` is ``(n_hops, N)`` in the hop
order of :func:`envs.core.chain.directed_hops`, column ``i - 1`` for step ``i``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from envs.core.chain import n_directed_hops
from envs.mission.world import World, as_world

if TYPE_CHECKING:  # pragma: no cover
    from baselines.milp.instance import MILPInstance
    from envs.scenario.model import Scenario

__all__ = ["StartState", "instance_from_scenario", "radius_window"]


@dataclass(frozen=True)
class StartState:
    """A mid-mission state of the UAVs.

    Attributes:
        positions_m: ``(n_p, 3)`` positions ``p_{i0}``.
        velocities_mps: ``(n_p, 3)`` the velocity flown just before, ``v_{i0 - 1}`` (None at the
            start of the mission: no acceleration charge for the first step, as in eq. (9)).
        step: mission step index ``i0`` (0 = the scenario's start).
    """

    positions_m: np.ndarray
    velocities_mps: np.ndarray | None
    step: int

    @classmethod
    def coerce(cls, state: Any, n_p: int) -> "StartState":
        """From a :class:`StartState` or a tuple ``(positions, velocities, step)``."""
        if isinstance(state, StartState):
            s = state
        else:
            try:
                pos, vel, step = state
            except (TypeError, ValueError):
                raise ValueError(
                    "start_state must be a StartState or a tuple (positions (n_p, 3), "
                    "previous velocities (n_p, 3) or None, step index)"
                ) from None
            s = cls(positions_m=pos, velocities_mps=vel, step=step)
        pos = np.array(s.positions_m, dtype=np.float64)
        if pos.shape != (n_p, 3) or not np.all(np.isfinite(pos)):
            raise ValueError(f"start_state positions must be a finite ({n_p}, 3) array, got shape {pos.shape}")
        vel = None
        if s.velocities_mps is not None:
            vel = np.array(s.velocities_mps, dtype=np.float64)
            if vel.shape != (n_p, 3) or not np.all(np.isfinite(vel)):
                raise ValueError(f"start_state velocities must be a finite ({n_p}, 3) array, got shape {vel.shape}")
        step = s.step
        if isinstance(step, bool) or not isinstance(step, (int, np.integer)) or step < 0:
            raise ValueError(f"start_state step must be an integer >= 0, got {step!r}")
        return cls(positions_m=pos, velocities_mps=vel, step=int(step))


def radius_window(r_con_m: Any, n_hops: int, n_total: int, i0: int, n_steps: int, init_m: float) -> np.ndarray:
    """The radii of steps ``i0 + 1 .. i0 + n_steps`` as an ``(n_hops, n_steps)`` array.

    ``r_con_m`` may be None (``init_m`` everywhere), a scalar, ``(n_hops,)`` per hop,
    ``(n_hops, n_steps)`` (already the window) or ``(n_hops, n_total)`` (the whole mission: the
    window's columns are taken).
    """
    if r_con_m is None:
        return np.full((n_hops, n_steps), float(init_m))
    r = np.asarray(r_con_m, dtype=np.float64)
    if r.ndim == 0:
        return np.full((n_hops, n_steps), float(r))
    if r.shape == (n_hops,):
        return np.repeat(r[:, None], n_steps, axis=1)
    if r.ndim == 2 and r.shape[0] == n_hops:
        if r.shape[1] == n_steps:
            return r.copy()
        if r.shape[1] == n_total and i0 + n_steps <= n_total:
            return r[:, i0 : i0 + n_steps].copy()
    raise ValueError(
        f"r_con_m: expected a scalar, ({n_hops},), ({n_hops}, {n_steps}) or ({n_hops}, {n_total}), got {r.shape}"
    )


def instance_from_scenario(
    world: "World | Scenario",
    *,
    r_con_m: Any = None,
    n_steps: int | None = None,
    start_state: Any = None,
    j_chain_max: float | None = None,
) -> "MILPInstance":
    """The MILP instance of a scenario (Table I values, stations, TIN, radii, start state).

    Args:
        world: the scenario's :class:`~envs.mission.world.World` (stations, TIN), or the scenario
            itself (a world is then built for it).
        r_con_m: radii ``R_pqi``; see :func:`radius_window` for the accepted shapes. Default
            ``scenario.milp.r_con_init_m`` everywhere.
        n_steps: horizon of this instance; default the rest of the mission,
            ``scenario.n_steps - i0``. It may not run past the mission's end.
        start_state: None (the scenario's start, ``i0 = 0``) or ``(positions (n_p, 3), previous
            velocities (n_p, 3) or None, i0)`` / a :class:`StartState` (receding horizon):
            ``p0 = positions``, ``v_prev = previous velocities`` (the acceleration from it is
            charged), ``step_offset = i0``.
        j_chain_max: optional bound (46) on ``J_chain``.

    Raises:
        ValueError: a start state, horizon or radius array of the wrong shape or range.
        baselines.milp.instance.InstanceError: data the MILP rejects.
    """
    from baselines.milp.instance import MILPInstance

    world = as_world(world)
    scenario = world.scenario
    n_p = scenario.n_uavs
    n_total = scenario.n_steps
    if start_state is None:
        state = StartState(positions_m=scenario.starts_m, velocities_mps=None, step=0)
    else:
        state = StartState.coerce(start_state, n_p)
    i0 = state.step
    if i0 >= n_total:
        raise ValueError(f"start_state step {i0} is at or past the mission's end (N = {n_total})")
    n = n_total - i0 if n_steps is None else int(n_steps)
    if n < 1:
        raise ValueError(f"n_steps must be >= 1, got {n}")
    if i0 + n > n_total:
        raise ValueError(f"the horizon {i0} + {n} steps runs past the mission's end (N = {n_total})")
    n_h = n_directed_hops(n_p)
    radii = radius_window(r_con_m, n_h, n_total, i0, n, scenario.milp.r_con_init_m)
    stations = world.stations_m
    a = scenario.area
    m = scenario.milp
    return MILPInstance(
        dt_s=float(scenario.time.dt_s),
        n_steps=n,
        p0_m=state.positions_m,
        v_min_mps=scenario.uav_array("v_min_mps"),
        v_max_mps=scenario.uav_array("v_max_mps"),
        v_cruise_mps=scenario.uav_array("v_cruise_mps"),
        t_p=scenario.uav_array("t_p"),
        g_p=scenario.uav_array("g_p"),
        r_acc=np.array([u.r_acc for u in scenario.uavs], dtype=np.float64),
        area_min_m=np.array([a.x_min, a.y_min, a.z_min]),
        area_max_m=np.array([a.x_max, a.y_max, a.z_max]),
        no_fly_m=scenario.no_fly_array,
        d_col_m=np.asarray(scenario.safety.collision_box_m, dtype=np.float64),
        d_tin_m=float(scenario.safety.d_tin_m),
        base_m=stations[0],
        target_m=stations[1],
        tin=world.tin,
        r_con_m=radii,
        gamma_chain=float(m.gamma_chain),
        d_vel=int(m.d_vel),
        d_con=int(m.d_con),
        alpha_vel=float(m.alpha_vel),
        eps_con=float(m.eps_con_m),
        gravity_sign=str(m.gravity_sign),
        gravity_last_move_free=i0 + n == n_total,
        j_chain_max=j_chain_max,
        v_prev_mps=state.velocities_mps,
        step_offset=i0,
    )
