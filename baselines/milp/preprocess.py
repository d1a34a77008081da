"""Bounds implied by the model, and the paper's preprocessing (Algorithms 1 and 2, section III-F).

Everything here is derived from the instance alone and is *valid*: a value is fixed or a bound is
tightened only when every feasible point of the MILP satisfies it, so the optimum cannot change.

Speeds. Eqs. (4) and (20) give ``xi . v <= V_approx <= V_max`` for every direction of the speed set,
i.e. ``v`` lies in the polytope ``P = {u : xi . u <= V_max for all xi}`` (the polyhedral norm ball,
which *over*-approximates the sphere: Euclidean speeds up to ``V_max / r_in`` are feasible, where
``r_in`` is the inscribed-radius ratio of the set, 0.863 for D = 8). All reach bounds below are
taken over ``P``, not over the Euclidean ball of radius ``V_max``: the paper's Algorithms 1 and 2
use the Euclidean speed and distance, which is not valid for its own polyhedral model (they could
fix a binary that a feasible plan needs).

Algorithm 1, corrected. The paper's text (and its listing) has the two cases swapped: when the
nodes start farther apart than R (``d_pre > 0``), the hop is certainly OUT for the first steps, so
``b~ = 0`` and ``b_chain = 0`` there; when they start inside (``d_pre <= 0``) the hop is certainly IN
for the first steps (``b~ = 1``). We measure the hop with the MILP's own polyhedral norm ``N_con``
(the hop is up iff ``N_con(chi) <= R``, eqs. (21)-(22)) and bound its change with the triangle
inequality: ``|N_con(chi_i) - N_con(chi_0)| <= i dt (kappa V_p + kappa V_q)`` where
``kappa = max_{u in P(1)} N_con(u)`` (1 when D_con = D_vel) and a station's speed is 0. The test is
done per step with that step's ``R_pqi``, instead of the paper's ``floor(|d_pre| / (V_p + V_q))``
seconds for a time-invariant R.

Algorithm 2, corrected. ``b_tin_pit = 0`` when the horizontal distance from ``p_p0`` to triangle t
(point-to-triangle distance in 2-D, which is what eq. (44)'s flattened triangle computes) exceeds
``i dt V_max rho`` with ``rho = max_{u in P(1)} |u_xy|`` (1.08 for D = 8), the largest horizontal
speed the polytope allows. With ``b_tin_pit = 1`` the UAV is over triangle t ((35), (36), (39)), so
the fixing is valid.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.spatial import HalfspaceIntersection

from envs.core.chain import directed_hops
from envs.core.polyhedral import direction_set, polyhedral_norm

from .instance import MILPInstance

__all__ = [
    "SpeedPolytope",
    "speed_polytope",
    "derived_position_bounds",
    "reach_bounds",
    "node_reach_bounds",
    "point_triangle_distance_2d",
    "CommFixings",
    "TerrainFixings",
    "preprocess_communication",
    "preprocess_terrain",
]


@dataclass(frozen=True)
class SpeedPolytope:
    """The unit polyhedral ball ``P(1) = {u : xi . u <= 1}`` of a direction set.

    Attributes:
        directions: ``(m, 3)`` distinct unit vectors of eq. (6).
        vertices: ``(k, 3)`` vertices of ``P(1)``.
        axis_extent: ``(3,)`` ``max_{u in P(1)} u_j`` (1 for D = 8: the axes are in the set).
        horizontal_radius: ``max_{u in P(1)} |(u_x, u_y)|``.
        euclid_radius: ``max_{u in P(1)} |u|`` (= 1 / inscribed-radius ratio).
    """

    directions: np.ndarray
    vertices: np.ndarray
    axis_extent: np.ndarray
    horizontal_radius: float
    euclid_radius: float


@lru_cache(maxsize=16)
def speed_polytope(d: int) -> SpeedPolytope:
    """Vertices and extents of the polyhedral unit ball for discretisation level ``d``."""
    xi = direction_set(d, unique=True)
    hs = np.hstack([xi, -np.ones((xi.shape[0], 1))])  # xi . u - 1 <= 0
    verts = HalfspaceIntersection(hs, np.zeros(3)).intersections
    verts = np.unique(np.round(verts, 12), axis=0)
    # guard: the vertices must satisfy every face (numerical check of the enumeration)
    if np.max(verts @ xi.T) > 1.0 + 1e-9:
        raise RuntimeError("speed polytope vertex enumeration failed")
    ext = np.max(verts, axis=0)
    # symmetric set: max u_j = max -u_j; round up by 1e-12 so bounds stay valid after rounding
    ext = np.maximum(ext, np.max(-verts, axis=0)) * (1.0 + 1e-12)
    return SpeedPolytope(
        directions=xi,
        vertices=verts,
        axis_extent=ext,
        horizontal_radius=float(np.max(np.linalg.norm(verts[:, :2], axis=1)) * (1.0 + 1e-12)),
        euclid_radius=float(np.max(np.linalg.norm(verts, axis=1)) * (1.0 + 1e-12)),
    )


def derived_position_bounds(instance: MILPInstance) -> tuple[np.ndarray, np.ndarray]:
    """Position bounds at steps i >= 1 implied by (13)-(15), (35)-(38) and (41).

    x and y lie in the area and in the TIN's bounding box ((35), (36): convex combination of
    vertices); z lies in the area and above ``min_l h_l + d_TIN`` ((37), (41)).
    """
    tin = instance.tin_data
    lo = instance.area_min_m.copy()
    hi = instance.area_max_m.copy()
    lo[:2] = np.maximum(lo[:2], tin.vertices_m[:, :2].min(axis=0))
    hi[:2] = np.minimum(hi[:2], tin.vertices_m[:, :2].max(axis=0))
    lo[2] = max(lo[2], float(tin.vertices_m[:, 2].min()) + instance.d_tin_m)
    return lo, hi


def reach_bounds(instance: MILPInstance, *, use_derived: bool = True) -> tuple[np.ndarray, np.ndarray, bool]:
    """Per-axis bounds on every UAV position, ``(N+1, n_p, 3)`` each, and a consistency flag.

    ``p_pi`` lies within ``p_p0 +- i dt V_max c`` (c = axis extent of the speed polytope) and, for
    ``i >= 1``, in the area (and the derived bounds when ``use_derived``). The flag is False when
    some interval is empty (the instance is infeasible); the returned intervals then fall back to
    the area bounds where empty, so that big-M values stay finite and the solver proves it.
    """
    n = instance.n_steps
    poly = speed_polytope(instance.d_vel)
    steps = np.arange(n + 1, dtype=float)[:, None, None]
    vbox = instance.v_max_mps[None, :, None] * poly.axis_extent[None, None, :]
    lo = instance.p0_m[None] - steps * instance.dt_s * vbox
    hi = instance.p0_m[None] + steps * instance.dt_s * vbox
    if use_derived:
        a_lo, a_hi = derived_position_bounds(instance)
    else:
        a_lo, a_hi = instance.area_min_m, instance.area_max_m
    lo[1:] = np.maximum(lo[1:], a_lo[None, None, :])
    hi[1:] = np.minimum(hi[1:], a_hi[None, None, :])
    ok = bool(np.all(lo <= hi + 1e-9))
    if not ok:
        bad = lo > hi
        lo = np.where(bad, np.broadcast_to(instance.area_min_m, lo.shape), lo)
        hi = np.where(bad, np.broadcast_to(instance.area_max_m, hi.shape), hi)
    return lo, hi, ok


def node_reach_bounds(instance: MILPInstance, lo: np.ndarray, hi: np.ndarray, node: int, i: int) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of node ``node`` at step ``i`` (a station's bounds are its fixed position)."""
    fixed = instance.node_position(node)
    if fixed is not None:
        return fixed, fixed
    return lo[i, node - 1], hi[i, node - 1]


def point_triangle_distance_2d(point: np.ndarray, tri: np.ndarray) -> float:
    """Euclidean distance in the plane from ``point (2,)`` to the closed triangle ``tri (3, 2)``."""
    p = np.asarray(point, dtype=float)
    a, b, c = (np.asarray(t, dtype=float) for t in tri)
    # inside test with barycentric signs (degenerate triangles fall through to edge distances)
    v0, v1, v2 = c - a, b - a, p - a
    den = v0[0] * v1[1] - v1[0] * v0[1]
    if abs(den) > 1e-12:
        s1 = (v2[0] * v1[1] - v1[0] * v2[1]) / den
        s2 = (v0[0] * v2[1] - v2[0] * v0[1]) / den
        if s1 >= 0 and s2 >= 0 and s1 + s2 <= 1:
            return 0.0

    def seg(p: np.ndarray, u: np.ndarray, w: np.ndarray) -> float:
        d = w - u
        L2 = float(d @ d)
        t = 0.0 if L2 == 0 else min(1.0, max(0.0, float((p - u) @ d) / L2))
        return float(np.linalg.norm(p - (u + t * d)))

    return min(seg(p, a, b), seg(p, b, c), seg(p, c, a))


@dataclass(frozen=True)
class CommFixings:
    """Result of Algorithm 1.

    Attributes:
        b_con: ``(n_hops, N)`` int: -1 free, 0 certainly out, 1 certainly in (step i at column i-1).
        b_chain_zero: ``(N,)`` bool: ``b_chain_i = 0`` because some hop is certainly out.
        lower_bound_m, upper_bound_m: ``(n_hops, N)`` the bounds on ``N_con(chi_pqi)`` used.
    """

    b_con: np.ndarray
    b_chain_zero: np.ndarray
    lower_bound_m: np.ndarray
    upper_bound_m: np.ndarray

    @property
    def n_fixed(self) -> int:
        return int(np.sum(self.b_con >= 0) + np.sum(self.b_chain_zero))


def _con_kappa(d_vel: int, d_con: int) -> float:
    """``max_{u in P_vel(1)} N_con(u)``: a bound on the hop-norm of a unit-speed move."""
    verts = speed_polytope(d_vel).vertices
    return float(np.max(polyhedral_norm(verts, direction_set(d_con))) * (1.0 + 1e-12))


def preprocess_communication(instance: MILPInstance) -> CommFixings:
    """Algorithm 1 (eqs. 42-43), with the cases the right way round and the MILP's own norm.

    For directed hop (p, q) and step i, with ``n0 = N_con(pos_p(0) - pos_q(0))`` and
    ``s = i dt kappa (V_p + V_q)``: if ``n0 - s > R_pqi`` the hop is certainly out
    (``b~ = 0``, ``b_chain = 0``); if ``n0 + s <= R_pqi`` it is certainly in (``b~ = 1``).
    """
    n, n_p = instance.n_steps, instance.n_uav
    xi = direction_set(instance.d_con)
    kappa = _con_kappa(instance.d_vel, instance.d_con)
    hops = directed_hops(n_p)
    fixed = np.full((len(hops), n), -1, dtype=np.int8)
    lo_b = np.zeros((len(hops), n))
    hi_b = np.zeros((len(hops), n))

    def pos0(node: int) -> np.ndarray:
        st = instance.node_position(node)
        return st if st is not None else instance.p0_m[node - 1]

    def vmax(node: int) -> float:
        return 0.0 if instance.node_position(node) is not None else float(instance.v_max_mps[node - 1])

    steps = np.arange(1, n + 1, dtype=float)
    for h, (a, b) in enumerate(hops):
        n0 = float(polyhedral_norm(pos0(a) - pos0(b), xi))
        s = steps * instance.dt_s * kappa * (vmax(a) + vmax(b))
        lo_b[h] = n0 - s
        hi_b[h] = n0 + s
        r = instance.r_con_m[h]
        # margins of 1e-9 relative keep the fixings valid under floating-point rounding
        out = lo_b[h] > r * (1 + 1e-9) + 1e-9
        inside = hi_b[h] <= r * (1 - 1e-9) - 1e-9
        fixed[h, out] = 0
        fixed[h, inside] = 1
    return CommFixings(
        b_con=fixed,
        b_chain_zero=np.any(fixed == 0, axis=0),
        lower_bound_m=lo_b,
        upper_bound_m=hi_b,
    )


@dataclass(frozen=True)
class TerrainFixings:
    """Result of Algorithm 2: ``b_tin_zero (N, n_p, T)`` True where ``b_tin_pit = 0`` (step i at row i-1)."""

    b_tin_zero: np.ndarray
    distance_m: np.ndarray  # (n_p, T) horizontal distance from p_p0 to each triangle

    @property
    def n_fixed(self) -> int:
        return int(np.sum(self.b_tin_zero))


def preprocess_terrain(instance: MILPInstance) -> TerrainFixings:
    """Algorithm 2: ``b_tin_pit = 0`` for triangles out of horizontal reach after i steps."""
    tin = instance.tin_data
    n, n_p = instance.n_steps, instance.n_uav
    rho = speed_polytope(instance.d_vel).horizontal_radius
    tri_xy = tin.vertices_m[tin.triangles][:, :, :2]  # (T, 3, 2)
    dist = np.array(
        [[point_triangle_distance_2d(instance.p0_m[p, :2], tri) for tri in tri_xy] for p in range(n_p)]
    )
    reach = np.arange(1, n + 1, dtype=float)[:, None] * instance.dt_s * instance.v_max_mps[None, :] * rho
    zero = dist[None, :, :] > reach[:, :, None] * (1 + 1e-9) + 1e-9
    return TerrainFixings(b_tin_zero=zero, distance_m=dist)
