"""Vehicle model: dynamics (2), bounds (13)-(15), speed approximation (4), (5), (7), (20), acceleration (9)-(11).

Big-M of (5). The paper's (8), ``M = max {alpha xi . v - V_approx}``, has the wrong sign: (5) must
be slack when ``b = 0``, i.e. ``M >= V_approx - alpha xi . v`` for every feasible point. With (4) and
a symmetric direction set, ``xi . v >= -V_approx``, so ``V_approx - alpha xi . v <= (1 + alpha)
V_approx <= (1 + alpha) V_max``. ``M = (1 + alpha) V_max`` is valid, and tight (attained by
``v = -V_max xi``, ``V_approx = V_max``). It is smaller than the ``V_max (1 + alpha ||xi||_1)`` of a
velocity box. The printed value, ``alpha V_max - V_min`` in effect, would cap the speed of UAV 1
near 21.6 m/s.

Speed set. The printed (7) sums k = 1..D, l = 1..D/2 while (4)-(5) use k = 1..D/2, l = 1..D: the
same index set written transposed. The ``paper`` formulation uses the printed 32 (k, l) pairs of
(6) for D = 8 (the poles repeat: six copies each of (0, 0, +-1)); ``compact`` uses the 26 distinct
directions. Duplicates change no constraint of (4) and let (5)/(7) pick one of several identical
rows, so the optimum is the same.

Velocity bounds. ``|v_j| <= V_max c_j`` (c_j = axis extent of the polyhedral unit ball, 1 for D = 8)
is implied by (4) and (20); it is added as variable bounds in both formulations (it only helps LP
presolve and makes the big-M derivations explicit).
"""

from __future__ import annotations

import numpy as np
import pulp

from envs.core.polyhedral import direction_set

from .model_base import AXES, Builder, affine
from .preprocess import speed_polytope


def build_positions(b: Builder) -> tuple[np.ndarray, np.ndarray]:
    """Variables p (i = 1..N), v (i = 0..N-1) and the dynamics (2).

    Returns ``p`` as an object array ``(N+1, n_p, 3)`` whose row 0 holds the constants ``p_p0``,
    and ``v`` as ``(N, n_p, 3)``.
    """
    inst = b.instance
    n, n_p = inst.n_steps, inst.n_uav
    ext = speed_polytope(inst.d_vel).axis_extent
    p = np.empty((n + 1, n_p, 3), dtype=object)
    v = np.empty((n, n_p, 3), dtype=object)
    for q in range(n_p):
        for j in range(3):
            p[0, q, j] = float(inst.p0_m[q, j])
            vb = float(inst.v_max_mps[q] * ext[j])
            for i in range(1, n + 1):
                # (13)-(15) as variable bounds, i = 1..N (compact: tightened by reachability)
                p[i, q, j] = b.var(f"p_{q + 1}_{i}_{AXES[j]}", float(b.lo[i, q, j]), float(b.hi[i, q, j]))
            for i in range(n):
                v[i, q, j] = b.var(f"v_{q + 1}_{i}_{AXES[j]}", -vb, vb)
    # (2) dynamics: p_{p,i+1} = p_{pi} + dt v_{pi}
    for i in range(n):
        for q in range(n_p):
            for j in range(3):
                b.add(
                    affine([(1.0, p[i + 1, q, j]), (-1.0, p[i, q, j]), (-inst.dt_s, v[i, q, j])]),
                    pulp.LpConstraintEQ,
                    0.0,
                    f"dyn_{q + 1}_{i}_{AXES[j]}",
                )
    return p, v


def build_speed(b: Builder, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """V_approx, b_vel and (4), (5), (7), (20). Returns (V_approx (N, n_p), b_vel (N, n_p, m), directions)."""
    inst = b.instance
    n, n_p = inst.n_steps, inst.n_uav
    xi = direction_set(inst.d_vel, unique=b.compact)
    m = xi.shape[0]
    alpha = inst.alpha_vel
    V = np.empty((n, n_p), dtype=object)
    bv = np.empty((n, n_p, m), dtype=object)
    big_m = np.empty(n_p)
    for q in range(n_p):
        vmin, vmax = float(inst.v_min_mps[q]), float(inst.v_max_mps[q])
        big_m[q] = (1.0 + alpha) * vmax  # valid, tight big-M of (5); see module docstring
        for i in range(n):
            # (20) V_min <= V_approx <= V_max
            V[i, q] = b.var(f"V_approx_{q + 1}_{i}", vmin, vmax)
            for k in range(m):
                bv[i, q, k] = b.var(f"b_vel_{q + 1}_{i}_{k}", None, None, binary=True)
            for k in range(m):
                dot = [(xi[k, j], v[i, q, j]) for j in range(3)]
                # (4) v . xi_kl <= V_approx
                b.add(affine(dot + [(-1.0, V[i, q])]), pulp.LpConstraintLE, 0.0, f"vel4_{q + 1}_{i}_{k}")
                # (5) alpha v . xi_kl >= V_approx - M (1 - b_vel)
                b.add(
                    affine([(alpha * c, x) for c, x in dot] + [(-1.0, V[i, q]), (-big_m[q], bv[i, q, k])]),
                    pulp.LpConstraintGE,
                    -big_m[q],
                    f"vel5_{q + 1}_{i}_{k}",
                )
            # (7) exactly one direction is active
            b.add(affine([(1.0, bv[i, q, k]) for k in range(m)]), pulp.LpConstraintEQ, 1.0, f"vel7_{q + 1}_{i}")
    b.big_m["vel"] = big_m
    return V, bv, xi


def build_acceleration(b: Builder, v: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """w_acc and (10), (11) for i = 0..N-2; plus the step from ``v_prev`` when given.

    ``compact`` creates no ``w`` for a zero weight ``r_pj`` (it appears in no objective term and
    only in its own lower bounds, so it cannot change the optimum). ``w <= 2 V_max c_j`` is an
    implied bound.
    """
    inst = b.instance
    n, n_p = inst.n_steps, inst.n_uav
    ext = speed_polytope(inst.d_vel).axis_extent
    w = np.full((max(n - 1, 0), n_p, 3), None, dtype=object)
    w_prev = None
    if inst.v_prev_mps is not None:
        w_prev = np.full((n_p, 3), None, dtype=object)
    for q in range(n_p):
        for j in range(3):
            if b.compact and inst.r_acc[q, j] == 0.0:
                continue
            wub = float(2.0 * inst.v_max_mps[q] * ext[j])
            for i in range(n - 1):
                w[i, q, j] = b.var(f"w_acc_{q + 1}_{i}_{AXES[j]}", 0.0, wub)
                d = [(1.0, v[i + 1, q, j]), (-1.0, v[i, q, j])]
                # (10) (v_{j,p,i+1} - v_{j,p,i}) <= w
                b.add(affine(d + [(-1.0, w[i, q, j])]), pulp.LpConstraintLE, 0.0, f"acc10_{q + 1}_{i}_{AXES[j]}")
                # (11) -(v_{j,p,i+1} - v_{j,p,i}) <= w
                b.add(
                    affine([(-c, x) for c, x in d] + [(-1.0, w[i, q, j])]),
                    pulp.LpConstraintLE,
                    0.0,
                    f"acc11_{q + 1}_{i}_{AXES[j]}",
                )
            if w_prev is not None:
                vp = float(inst.v_prev_mps[q, j])
                wp_ub = float(inst.v_max_mps[q] * ext[j] + abs(vp))
                w_prev[q, j] = b.var(f"w_acc_prev_{q + 1}_{AXES[j]}", 0.0, wp_ub)
                # receding horizon: |v_0 - v_prev| <= w_prev, same form as (10)-(11)
                b.add(affine([(1.0, v[0, q, j]), (-1.0, w_prev[q, j])]), pulp.LpConstraintLE, vp, f"accprev10_{q + 1}_{AXES[j]}")
                b.add(affine([(-1.0, v[0, q, j]), (-1.0, w_prev[q, j])]), pulp.LpConstraintLE, -vp, f"accprev11_{q + 1}_{AXES[j]}")
    return w, w_prev
