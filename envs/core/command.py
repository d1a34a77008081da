"""The vehicle's command pipeline: environment actions to applied velocities, and back.

An action is ``a`` in ``[-1, 1]^3`` per UAV; the commanded velocity is ``a * V_max`` (per axis,
the UAV's own ``V_max``, m/s), optionally held to ``|v_i - v_{i-1}| <= accel_lim`` per axis, and
then projected onto the MILP's speed set: with ``N(v) = max_kl v . xi_kl`` over the ``D_vel``
directions of eq. (6), the feasible velocities are ``N(v) <= V_max`` and
``alpha_vel N(v) >= V_min`` (eqs. 4-7, 20). A velocity outside is scaled along its ray onto the
nearest boundary, a velocity inside is kept, and a zero command takes the direction of the
previous velocity (east if there is none) at the slowest feasible speed ``N(v) = V_min / alpha``.

Why a projection and not a penalty: a plan of the MILP lies in that set, so its velocities
replayed as actions (:func:`actions_from_velocities`) come back unchanged, and the environment, the
planner's ITM check and the evaluator all fly the same velocities.

:func:`command_step` is the compiled form for one step (no allocation: the environment calls it
every step); :func:`velocities_from_actions` runs it over a sequence of steps;
:func:`project_to_speed_set` is the projection alone.
"""

from __future__ import annotations

import numba
import numpy as np

from envs.core.polyhedral import polyhedral_norm_xyz

__all__ = ["actions_from_velocities", "command_step", "velocities_from_actions", "project_to_speed_set"]


def actions_from_velocities(velocities_mps: np.ndarray, v_max_mps: np.ndarray) -> np.ndarray:
    """The float64 actions ``clip(v / V_max, -1, 1)`` that command velocities ``v``.

    Args:
        velocities_mps: ``(..., n_p, 3)`` velocities, m/s.
        v_max_mps: ``(n_p,)`` maximum speeds, m/s.

    Returns:
        ``(..., n_p, 3)`` float64. A velocity of the speed set comes back from
        :func:`velocities_from_actions` (and from the environment's step) unchanged to rounding;
        the clip only removes what the environment would clip anyway.
    """
    v = np.asarray(velocities_mps, dtype=np.float64)
    v_max = np.asarray(v_max_mps, dtype=np.float64).reshape(-1, 1)
    return np.clip(v / v_max, -1.0, 1.0)


@numba.njit(cache=True)
def _project_kernel(v, v_min, v_max, alpha, dirs, fallback, rel_tol, out, changed):
    """Writes the projection of ``v (n, 3)`` into ``out`` and whether it moved into ``changed``."""
    for k in range(v.shape[0]):
        x, y, z = v[k, 0], v[k, 1], v[k, 2]
        nrm = polyhedral_norm_xyz(x, y, z, dirs)
        fast = nrm > v_max[k] * (1.0 + rel_tol)
        slow = alpha * nrm < v_min[k] * (1.0 - rel_tol)
        changed[k] = fast or slow
        if fast:
            s = v_max[k] / nrm
            out[k, 0], out[k, 1], out[k, 2] = x * s, y * s, z * s
        elif slow:
            if x == 0.0 and y == 0.0 and z == 0.0:
                x, y, z = fallback[k, 0], fallback[k, 1], fallback[k, 2]
                if not (np.isfinite(x) and np.isfinite(y) and np.isfinite(z)) or (x == 0.0 and y == 0.0 and z == 0.0):
                    x, y, z = 1.0, 0.0, 0.0  # east
            m = max(abs(x), abs(y), abs(z))  # unit max-norm first: safe for subnormal commands
            x, y, z = x / m, y / m, z / m
            s = (v_min[k] / alpha) / polyhedral_norm_xyz(x, y, z, dirs)
            out[k, 0], out[k, 1], out[k, 2] = x * s, y * s, z * s
        else:
            out[k, 0], out[k, 1], out[k, 2] = x, y, z


@numba.njit(cache=True)
def command_step(actions, v_prev, v_min, v_max, alpha, dirs, accel_lim, rel_tol, cmd, v, changed):
    """One step of the pipeline for ``n_p`` UAVs, written into ``cmd``, ``v`` and ``changed``.

    Args:
        actions: ``(n_p, 3)`` float64 actions (finite values outside ``[-1, 1]`` are clipped).
        v_prev: ``(n_p, 3)`` the previous applied velocity, m/s (the acceleration limit's
            reference and the direction of a zero command; zeros at an episode's start).
        v_min, v_max: ``(n_p,)`` m/s. alpha: ``alpha_vel``. dirs: ``(m, 3)`` ``D_vel`` directions.
        accel_lim: ``(n_p,)`` largest change per axis and step, m/s; negative: no limit.
        rel_tol: relative tolerance within which a command counts as inside the speed set.
        cmd: out, ``(n_p, 3)`` the command before the projection, m/s.
        v: out, ``(n_p, 3)`` the applied velocity, m/s.
        changed: out, ``(n_p,)`` bool, whether the projection moved the command.

    Returns:
        The index of the first UAV with a non-finite action (then no output is written), else -1.
    """
    n = actions.shape[0]
    for k in range(n):
        for a in range(3):
            if not np.isfinite(actions[k, a]):
                return k
    for k in range(n):
        for a in range(3):
            x = min(max(actions[k, a], -1.0), 1.0) * v_max[k]
            if accel_lim[k] >= 0.0:
                x = v_prev[k, a] + min(max(x - v_prev[k, a], -accel_lim[k]), accel_lim[k])
            cmd[k, a] = x
    _project_kernel(cmd, v_min, v_max, alpha, dirs, v_prev, rel_tol, v, changed)
    return -1


def velocities_from_actions(
    actions: np.ndarray,
    v_min_mps: np.ndarray,
    v_max_mps: np.ndarray,
    alpha_vel: float,
    vel_dirs: np.ndarray,
    *,
    v_prev_mps: np.ndarray | None = None,
    accel_lim_mps: np.ndarray | None = None,
    rel_tol: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The velocities ``T`` consecutive actions apply, step by step as the environment does.

    Args:
        actions: ``(T, n_p, 3)`` actions.
        v_min_mps, v_max_mps: ``(n_p,)`` m/s. alpha_vel: ``alpha_vel``. vel_dirs: ``(m, 3)``.
        v_prev_mps: ``(n_p, 3)`` the velocity flown before the first action, m/s; None: an
            episode's start (zero, and no acceleration limit at the first step).
        accel_lim_mps: ``(n_p,)`` largest change per axis and step, m/s; None: no limit.
        rel_tol: see :func:`command_step`.

    Returns:
        ``(velocities (T, n_p, 3), commanded (T, n_p, 3), projected (T, n_p) bool)``.

    Raises:
        ValueError: a non-finite action (naming the step and the UAV).
    """
    a = np.ascontiguousarray(actions, dtype=np.float64)
    t, n = a.shape[0], a.shape[1]
    v_min = np.ascontiguousarray(v_min_mps, dtype=np.float64).reshape(n)
    v_max = np.ascontiguousarray(v_max_mps, dtype=np.float64).reshape(n)
    dirs = np.ascontiguousarray(vel_dirs, dtype=np.float64)
    no_lim = np.full(n, -1.0)
    lim = no_lim if accel_lim_mps is None else np.ascontiguousarray(accel_lim_mps, dtype=np.float64).reshape(n)
    prev = np.zeros((n, 3)) if v_prev_mps is None else np.ascontiguousarray(v_prev_mps, dtype=np.float64).reshape(n, 3)
    vel = np.empty((t, n, 3))
    cmd = np.empty((t, n, 3))
    projected = np.empty((t, n), dtype=np.bool_)
    for i in range(t):
        first_free = i == 0 and v_prev_mps is None
        bad = command_step(a[i], prev, v_min, v_max, float(alpha_vel), dirs, no_lim if first_free else lim,
                           float(rel_tol), cmd[i], vel[i], projected[i])
        if bad >= 0:
            raise ValueError(f"non-finite action at step {i} for UAV {bad}")
        prev = vel[i]
    return vel, cmd, projected


def project_to_speed_set(
    v: np.ndarray,
    v_min: np.ndarray,
    v_max: np.ndarray,
    alpha_vel: float,
    vel_dirs: np.ndarray,
    fallback: np.ndarray | None = None,
    rel_tol: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Project velocities onto the MILP's speed set by scaling along their rays.

    A velocity inside (to ``rel_tol``) is returned unchanged; one with ``N(v) > V_max`` is scaled
    to ``N = V_max``; one with ``alpha N(v) < V_min`` to ``N = V_min / alpha``; a zero velocity
    takes the direction of ``fallback`` (east if that is zero or None) at ``N = V_min / alpha``.

    Args:
        v: ``(n, 3)`` velocities, m/s. v_min, v_max: ``(n,)`` m/s. alpha_vel: ``alpha_vel``.
        vel_dirs: ``(m, 3)`` ``D_vel`` directions. fallback: ``(n, 3)`` or None.
        rel_tol: relative tolerance within which a velocity counts as inside.

    Returns:
        ``(projected (n, 3), changed (n,) bool)``.
    """
    v = np.ascontiguousarray(v, dtype=np.float64).reshape(-1, 3)
    n = v.shape[0]
    fb = np.zeros((n, 3)) if fallback is None else np.ascontiguousarray(fallback, dtype=np.float64).reshape(n, 3)
    out = np.empty((n, 3))
    changed = np.empty(n, dtype=np.bool_)
    _project_kernel(v, np.ascontiguousarray(v_min, dtype=np.float64).reshape(n),
                    np.ascontiguousarray(v_max, dtype=np.float64).reshape(n), float(alpha_vel),
                    np.ascontiguousarray(vel_dirs, dtype=np.float64), fb, float(rel_tol), out, changed)
    return out, changed
