"""The polyhedral approximations of the Euclidean norm used by the paper's MILP.

Eq. (6) defines unit vectors

    xi_kl = (cos(theta_k) sin(phi_l), sin(theta_k) sin(phi_l), cos(phi_l)),
    theta_k = 2 pi k / D,  phi_l = 2 pi l / D,  k = 1..D/2,  l = 1..D.

They serve twice: for the speed approximation ``V_approx`` of eqs. (4)-(7) (with ``D = D_vel``) and
for the polyhedral communication ball of eqs. (21)-(25) (with ``D = D_con``).

For ``D = 8`` the index set has 32 pairs but only 26 distinct directions: at ``phi = pi`` and
``phi = 2 pi`` every ``theta`` gives the same pole. Duplicates change no maximum, so
:func:`direction_set` returns the distinct directions by default. The set is symmetric
(``xi`` and ``-xi`` both belong to it), so :func:`polyhedral_norm` is a norm.

The MILP (``baselines``), the environment and the evaluator all call these functions, so that the
planner and the world measure speed and hop length with the same polyhedron.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["direction_set", "polyhedral_norm", "polyhedral_norm_xyz", "inscribed_radius_ratio"]

_ZERO_TOL = 1e-12


def direction_set(d: int, *, unique: bool = True) -> np.ndarray:
    """Unit vectors ``xi_kl`` of eq. (6).

    Args:
        d: discretisation level ``D`` (even integer >= 4), e.g. ``D_vel`` or ``D_con``.
        unique: drop repeated directions (the poles); with ``False`` all ``D/2 * D`` pairs are
            returned in the paper's (k, l) order, k outer.

    Returns:
        Array of shape ``(m, 3)``; components below 1e-12 in magnitude are set to exactly zero
        (``cos(pi/2) = 6e-17`` would otherwise leak into MILP coefficients).
    """
    if not isinstance(d, (int, np.integer)) or d < 4 or d % 2:
        raise ValueError(f"discretisation level D must be an even integer >= 4, got {d!r}")
    k = np.arange(1, d // 2 + 1)
    l = np.arange(1, d + 1)
    theta = 2.0 * np.pi * k / d
    phi = 2.0 * np.pi * l / d
    th, ph = np.meshgrid(theta, phi, indexing="ij")
    xi = np.stack(
        [np.cos(th) * np.sin(ph), np.sin(th) * np.sin(ph), np.cos(ph)], axis=-1
    ).reshape(-1, 3)
    xi[np.abs(xi) < _ZERO_TOL] = 0.0
    if not unique:
        return xi
    _, first = np.unique(np.round(xi, 12), axis=0, return_index=True)
    return xi[np.sort(first)]


def polyhedral_norm(v: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """``max_kl v . xi_kl``: the polyhedral norm of vectors ``v``.

    Args:
        v: array of shape ``(..., 3)`` (metres, or metres per second).
        directions: ``(m, 3)`` from :func:`direction_set`.

    Returns:
        Array of shape ``v.shape[:-1]``, in the unit of ``v``. It never exceeds the Euclidean norm,
        and is at least ``inscribed_radius_ratio(directions)`` times it.
    """
    v = np.asarray(v, dtype=np.float64)
    return (v @ directions.T).max(axis=-1)


@numba.njit(cache=True)
def polyhedral_norm_xyz(x: float, y: float, z: float, directions: np.ndarray) -> float:
    """:func:`polyhedral_norm` of the one vector ``(x, y, z)``, compiled for use inside other
    kernels (the speed-set projection, the proxy hop lengths): ``max_j (x, y, z) . directions[j]``.

    Args:
        x, y, z: components, in any unit (metres, metres per second).
        directions: ``(m, 3)`` from :func:`direction_set`.

    Returns:
        The norm, in the unit of the components (``-inf`` for ``m = 0``).
    """
    best = -np.inf
    for j in range(directions.shape[0]):
        s = x * directions[j, 0] + y * directions[j, 1] + z * directions[j, 2]
        if s > best:
            best = s
    return best


def inscribed_radius_ratio(directions: np.ndarray, n_samples: int = 20000, seed: int = 0) -> float:
    """Estimate of ``min over unit u of max_kl u . xi_kl``, the worst-case under-estimate factor.

    Computed by dense sampling of the unit sphere (a lower-bound check for docs and tests, not
    used by the models).
    """
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(n_samples, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return float(np.min(polyhedral_norm(u, directions)))
